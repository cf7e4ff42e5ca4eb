% Reified Contact and Movement situations, their persistence, and Transportation.

% A Contact situation per touching pair, id contact(A,B) with A < B, so the same contact keeps
% its id while it holds. It persists until perception says -contacts for the pair, or one of
% the pair is known by another id now (renamed/1, 20_support.lp); evidence about the old id in a
% later frame is evidence again.
holds(contact(A,B)) :- ev(contact,A,B), A < B.
holds(contact(A,B)) :- prev(contact(A,B)), not ev(ncontact,A,B), entity(A), entity(B),
                       not renamed(A), not renamed(B).
touching(A,B) :- holds(contact(A,B)).
touching(B,A) :- holds(contact(A,B)).

% A Movement situation movement(A): A moves relative to the floor. It persists until
% perception reports stillness relative to the floor.
holds(movement(A)) :- moving(A), entity(A).
holds(movement(A)) :- prev(movement(A)), not still(A), entity(A), not renamed(A).

% Transportation: a Movement and a Support that share the supportee.
holds(transportation(E,R)) :- holds(support(E,R)), holds(movement(E)).
