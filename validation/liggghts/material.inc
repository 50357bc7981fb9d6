# Shared material block. Expects variables: e mu muw mur murw (see README); E (Young's modulus,
# Pa) defaults to 5e6 (a stiffer E needs a shorter timestep: dt ~ 1/sqrt(E)).
variable rmodel index cdt
variable E index 5.e6
# atom type 1 = grain, type 2 = wall (friction muw, rolling murw), type 3 = frictionless wall.
fix m1 all property/global youngsModulus peratomtype ${E} ${E} ${E}
fix m2 all property/global poissonsRatio peratomtype 0.3 0.3 0.3
fix m3 all property/global coefficientRestitution peratomtypepair 3 ${e} ${e} ${e} ${e} ${e} ${e} ${e} ${e} ${e}
fix m4 all property/global coefficientFriction peratomtypepair 3 ${mu} ${muw} 0.0 ${muw} ${muw} 0.0 0.0 0.0 0.0
fix m5 all property/global coefficientRollingFriction peratomtypepair 3 ${mur} ${murw} 0.0 ${murw} ${murw} 0.0 0.0 0.0 0.0
pair_style gran model hertz tangential history rolling_friction ${rmodel}
pair_coeff * *
