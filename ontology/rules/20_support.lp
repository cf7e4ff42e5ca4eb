% Support: axioms (12)-(16).

% (16) diagnosis: a typical object touching something below it and not moving down is the
% supportee of a Support situation support(E,R) with that supporter.
holds(support(E,R)) :- touching(E,R), below(R,E), -moves_dir(E,down), typical(E), entity(E),
                       entity(R).

% Persistence: a believed Support holds until an expectation fails.
% (14) a supportee does not move down; (12)-(13) with (4) a supporter touches its supportee.
fails(support(E,R),moves_down) :- prev(support(E,R)), moves_dir(E,down).
fails(support(E,R),no_contact) :- prev(support(E,R)), ev(ncontact,E,R).
fails(support(E,R),unknown_entity) :- prev(support(E,R)), not entity(E).
fails(support(E,R),unknown_entity) :- prev(support(E,R)), not entity(R).
% A participant known by another id now (fact renamed(Old,New), known to the robot without
% seeing it: a goal's object that perception lost while the robot carried it and saw again as a
% new track): one thing is not in two places, so what was believed of the old id ends. Live
% (full143), a mug unhooked and set on the table kept Support by its hook under its old id,
% and the next trials found that hook "taken".
renamed(X) :- renamed(X,New).
fails(support(E,R),renamed) :- prev(support(E,R)), renamed(E).
fails(support(E,R),renamed) :- prev(support(E,R)), renamed(R).
failed(S) :- fails(S,Why).
holds(support(E,R)) :- prev(support(E,R)), not failed(support(E,R)).

% (12) a support situation has a supportee and a supporter (the arguments of support(E,R)).
supportee(support(E,R),E) :- holds(support(E,R)).
supporter(support(E,R),R) :- holds(support(E,R)).

% (13) the supporter exerts an upward force lift(R,E) on the supportee.
force(lift(R,E)) :- holds(support(E,R)).
exerts(R,lift(R,E)) :- holds(support(E,R)).
affects(lift(R,E),E) :- holds(support(E,R)).
dir(lift(R,E),up) :- holds(support(E,R)).

% (15) the expectations of a believed Support become queries for the next iteration:
% movement of the supportee relative to the floor, and the supportee's contacts.
query(relative_movement,E,floor) :- holds(support(E,R)).
query(contact,E,"") :- holds(support(E,R)).
