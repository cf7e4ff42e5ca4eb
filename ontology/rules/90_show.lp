% What the reasoner reads back each iteration.
#show holds/1.
#show query/3.
#show fails/2.
#show conflict/3.
#show concept_instance/3.
#show below/2.
#show moves_dir/2.
#show -moves_dir/2.
#show unexplained/1.
