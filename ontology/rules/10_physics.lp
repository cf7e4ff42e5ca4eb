% Naive physics: axioms (1)-(11) of the paper. Skolem function terms name the individuals
% the existential heads ask for, so the same force or part gets the same id every iteration.
% Inputs: entity(O), cls(O,C) (asserted class), sub(C,D) (direct subclass in the ontology).

isa(O,C) :- cls(O,C).
isa(O,D) :- isa(O,C), sub(C,D).
% typical(O): an observed entity of class Object. The physics below reasons about entities;
% obj/1 adds their parts, by (8).
typical(O) :- isa(O,"Object").
obj(O) :- typical(O).
direction(up;down).
opposite(up,down).
opposite(down,up).

% (8) typical objects have only typical parts. (Gravity and (7) are applied to the whole
% entity, not again to each of its parts: a part moves with its whole. This also keeps obj/1
% out of the recursive core of the program, which made grounding grow quadratically.)
obj(P) :- typical(O), has_part(O,P).

% (2) gravity is a force with direction down.
force(F) :- gravity(F).
dir(F,down) :- gravity(F).

% (3) every typical object is affected by a gravity force grav(O) exerted by the floor.
gravity(grav(O)) :- typical(O).
exerts(floor,grav(O)) :- typical(O).
affects(grav(O),O) :- typical(O).

% (7) a typical object that does not move in the direction of a force on it is affected by a
% force react(O,D2) in the opposite direction, which it does not exert itself.
% directed(F,O,D): force F acts on O in direction D. (A separate atom so that the grounder
% joins F first; written inline the rule grounded in quadratic time.)
directed(F,O,D) :- affects(F,O), dir(F,D).
force(react(O,D2)) :- directed(F,O,D), typical(O), -moves_dir(O,D), opposite(D,D2).
affects(react(O,D2),O) :- force(react(O,D2)).
dir(react(O,D2),D2) :- force(react(O,D2)).

% (1) a force that affects something is exerted by something. For an upward reaction the
% exerter is abduced: by (4) and (6) it must touch the object. Candidates are the things the
% object touches that are not seen above it; the floor, anything seen below it, or a sole
% candidate is taken to exert it. A candidate touching at its side (a wall beside a hanging
% mug) yields to the one candidate that is not (the hook): a vertical surface cannot push up,
% though a side grip can (a gripper alone still supports what it holds).
% The robot's own gripper, open (it released what it held and has picked nothing since: known
% to the robot without seeing it, fact open_gripper(G)), holds nothing up though it may still
% touch it: a Contact with the open gripper that lingered after the release made the hook
% one of two candidates and no Support by it was believed.
% A candidate touches O at its side when perception saw a vertical surface there (-below) or
% when it is of a class of vertical surfaces (knowledge: a wall stands upright).
vertical_surface("Wall").
sideways(R,O) :- up_candidate(R,O), ev(nbelow,R,O).
sideways(R,O) :- up_candidate(R,O), isa(R,C), vertical_surface(C).
up_candidate(R,O) :- force(react(O,up)), touching(O,R), not ev(below,O,R), not open_gripper(R).
up_from_top(R,O) :- up_candidate(R,O), not sideways(R,O).
exerts(R,react(O,up)) :- up_candidate(R,O), R = floor.
exerts(R,react(O,up)) :- up_candidate(R,O), ev(below,R,O).
% A sole candidate touching only at its side does not push up unless it grips (friction
% needs a squeeze): live, a mug whose hook contact was hidden touched the wall at its back,
% and Support(mug, wall) was believed for 100 s (and made a concept MugSuppByWall).
side_only(R,O) :- sideways(R,O), not isa(R,"Gripper").
exerts(R,react(O,up)) :- up_candidate(R,O), #count{ R2 : up_candidate(R2,O) } = 1, not side_only(R,O).
exerts(R,react(O,up)) :- up_from_top(R,O), #count{ R2 : up_from_top(R2,O) } = 1.
% Among several candidates, the one the robot itself put the object on (fact placed_on(O,R),
% known to the robot without seeing it, while its goal judges the placing) is taken to exert
% it: live, a mug hung on a hook also touched pieces of that hook seen as other hooks and hook
% parts taken for grippers, no candidate was the sole one, and the goal undid a hang that held.
exerts(R,react(O,up)) :- up_candidate(R,O), placed_on(O,R).
exerted(react(O,D)) :- exerts(X,react(O,D)).
unexplained(react(O,up)) :- force(react(O,up)), not exerted(react(O,up)).

% (5) things that touch exert forces on one another: push(A,B) from A on B.
force(push(A,B)) :- touching(A,B).
exerts(A,push(A,B)) :- touching(A,B).
affects(push(A,B),B) :- touching(A,B).

% (4) a force exerted by anything but the floor means contact. (Parts of the floor only exist
% for contact forces, see (10), so they are not exempt.)
in_contact(O1,O2) :- exerts(O1,F), affects(F,O2), O1 != floor, O1 != O2.
% (6) the floor exerts an upward force only through contact.
in_contact(floor,O) :- exerts(floor,F), affects(F,O), dir(F,up).
in_contact(A,B) :- touching(A,B).
in_contact(B,A) :- in_contact(A,B).

% (9) exerting an upward force on something means being below it.
below(O1,O2) :- exerts(O1,F), affects(F,O2), dir(F,up), O1 != O2.
below(A,B) :- ev(below,A,B).

% (10) a force exerted by an entity is exerted by a part of it, and (11) a force affecting an
% entity affects a part of it. The part is region(O,X): the part of O through which O and X
% interact (for a contact it is what perception's contact mask shows). Parts are not split
% further, which keeps the model finite. Gravity acts on the whole object, so it gets no
% region (the region would be the object itself).
has_part(O,region(O,X)) :- entity(O), exerts(O,F), affects(F,X), entity(X), not gravity(F).
exerts(region(O,X),F) :- entity(O), exerts(O,F), affects(F,X), entity(X), not gravity(F).
has_part(O,region(O,X)) :- entity(O), affects(F,O), exerts(X,F), entity(X), not gravity(F).
affects(F,region(O,X)) :- entity(O), affects(F,O), exerts(X,F), entity(X), not gravity(F).
