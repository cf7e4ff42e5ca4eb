% (17) functional parts: a part X of a supportee of class C that touches a supporter of class
% H below X is an instance of the concept <C>SuppBy<H> (e.g. MugSuppByHook). A supportee that
% is itself a functional part (perception reporting a learned part as an object, input
% part_concept(C)) makes no concept of a part of a part; nor does a supporter that is one (a
% mug resting on another's handle is held by that mug: live, MugSuppByMugSuppByHook).
concept_instance(X,C,H) :- holds(support(M,R)), cls(M,C), cls(R,H), has_part(M,X),
                           in_contact(X,R), below(R,X), not part_concept(C), not part_concept(H).
concept(C,H) :- concept_instance(X,C,H).
