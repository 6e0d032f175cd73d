"""Test tolerances of the IK, each with its reason. SI units."""

#: Round trip FK -> IK -> FK (issue 3: 0.01 mm). IPOPT's constraint tolerance is 1e-9 mm on
#: the closed form, so the real gap is ~1e-12 m; the issue's number is the bar.
ROUND_TRIP_M = 1e-5

#: Required success rate of the round trip (issue 3).
ROUND_TRIP_SUCCESS = 0.99

#: Bounds and strokes: IPOPT honours the bounds exactly (honor_original_bounds) and the stroke
#: constraint to its constraint tolerance (1e-9 of max stroke); 1e-7 relative covers both.
LIMIT_REL = 1e-7

#: Closest point of an unreachable target vs the best of the sampled workspace: the IK is a
#: local optimisation from the table's nearest samples, so it must not be worse than any
#: sample by more than round-off; 1 um allows the 1e-6 redundancy weight in the
#: closest-point objective (it moves the optimum by << 1 um on TACTER).
CLOSEST_VS_SAMPLES_M = 1e-6

#: Redundancy: the cost at the IK solution vs at the configuration that generated the target
#: (both are exact solutions); 1e-9 absolute on O(0.1-1) costs is solver tolerance.
REDUNDANCY_COST_ABS = 1e-9

#: Clearance: the trilinear interpolant of a 0.5 mm sphere SDF differs from the exact distance
#: by at most 3 h^2 / (8 r) (three axes, curvature 1/r of the distance); 30 um covers a
#: 0.5 mm grid around a >= 3 mm sphere.
SDF_INTERP_M = 3e-5
