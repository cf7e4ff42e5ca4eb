% Interpretation of one frame of perception triples, with the conflict priority.
% Inputs: obs(P,A,B) for contacts, ncontacts, approaches, departs, stillness, nstillness,
% below, nbelow; obs(P,A) for moves_down, nmoves_down. "n" marks a negated triple (-p s o).

% Contact is symmetric: (contacts a b) is evidence about b and a too.
saw(contact,A,B) :- obs(contacts,A,B).
saw(contact,B,A) :- obs(contacts,A,B).
saw(ncontact,A,B) :- obs(ncontacts,A,B).
saw(ncontact,B,A) :- obs(ncontacts,A,B).

% Priority P1: contacts and -contacts of one pair in one frame cancel out; neither is used and
% the previous belief about the pair persists (see 30_schemas.lp).
conflict(contact,A,B) :- saw(contact,A,B), saw(ncontact,A,B), A < B.
contact_conflict(A,B) :- conflict(contact,A,B).
contact_conflict(B,A) :- conflict(contact,A,B).
ev(contact,A,B) :- saw(contact,A,B), not contact_conflict(A,B).
ev(ncontact,A,B) :- saw(ncontact,A,B), not contact_conflict(A,B).

% Relative movement is symmetric too; two different kinds for one pair conflict (P2).
relkind(approaches;departs;stillness).
rel(K,A,B) :- obs(K,A,B), relkind(K).
rel(K,B,A) :- obs(K,A,B), relkind(K).
rel(moving,A,B) :- obs(nstillness,A,B).
rel(moving,B,A) :- obs(nstillness,A,B).
conflict(relative_movement,A,B) :- rel(stillness,A,B), rel(K,A,B), K != stillness, A < B.
rel_conflict(A,B) :- conflict(relative_movement,A,B).
rel_conflict(B,A) :- conflict(relative_movement,A,B).
ev(K,A,B) :- rel(K,A,B), not rel_conflict(A,B).

% Vertical movement relative to the floor. Stillness relative to the floor also means "not
% moving down". Conflicting evidence cancels (P3).
down_ev(A,yes) :- obs(moves_down,A).
down_ev(A,no) :- obs(nmoves_down,A).
down_ev(A,no) :- ev(stillness,A,floor).
conflict(moves_down,A,"") :- down_ev(A,yes), down_ev(A,no).
moves_dir(A,down) :- down_ev(A,yes), not conflict(moves_down,A,"").
-moves_dir(A,down) :- down_ev(A,no), not conflict(moves_down,A,"").

% Movement relative to the floor (any direction) and stillness.
moving(A) :- ev(approaches,A,floor).
moving(A) :- ev(departs,A,floor).
moving(A) :- ev(moving,A,floor).
moving(A) :- moves_dir(A,down).
still(A) :- ev(stillness,A,floor), not moving(A).

% Optional evidence of vertical order; "below a b" and "below b a" together conflict (P4).
conflict(below,A,B) :- obs(below,A,B), obs(below,B,A), A < B.
conflict(below,A,B) :- obs(below,A,B), obs(nbelow,A,B).
below_conflict(A,B) :- conflict(below,A,B).
below_conflict(B,A) :- conflict(below,A,B).
ev(below,A,B) :- obs(below,A,B), not below_conflict(A,B).
% "-below a b": a touches b at its side (a vertical surface there: a wall, a mug beside).
ev(nbelow,A,B) :- obs(nbelow,A,B), not below_conflict(A,B).
