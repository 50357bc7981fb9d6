# Shared material block. Expects variables: e mu muw mur murw (see README).
variable rmodel index cdt
# atom type 1 = grain, type 2 = wall (friction muw, rolling murw), type 3 = frictionless wall.
fix m1 all property/global youngsModulus peratomtype 5.e6 5.e6 5.e6
fix m2 all property/global poissonsRatio peratomtype 0.3 0.3 0.3
fix m3 all property/global coefficientRestitution peratomtypepair 3 ${e} ${e} ${e} ${e} ${e} ${e} ${e} ${e} ${e}
fix m4 all property/global coefficientFriction peratomtypepair 3 ${mu} ${muw} 0.0 ${muw} ${muw} 0.0 0.0 0.0 0.0
fix m5 all property/global coefficientRollingFriction peratomtypepair 3 ${mur} ${murw} 0.0 ${murw} ${murw} 0.0 0.0 0.0 0.0
pair_style gran model hertz tangential history rolling_friction ${rmodel}
pair_coeff * *
