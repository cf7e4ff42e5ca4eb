"""Image-schematic reasoning: ontology vocabulary, rules (ontology/rules/*.lp, clingo), belief
state, expectations -> queries, goals -> decisions, functional-part concepts."""
