"""Tolerances of the anatomy tests, each with its reason."""

import math

# Grid spacing used in the tests, m (the issue asks for <= 0.25 mm where the robot travels).
SPACING = 0.25e-3
# Trilinear interpolation of an exact 1-Lipschitz distance at the cell's nodes is off by at
# most the weighted distance to the corners, <= half the voxel diagonal (acceptance criterion).
GRID_VS_EXACT = 0.5 * math.sqrt(3.0) * SPACING
# Grid values are stored as float32 metres: 1e-7 m of rounding on top of the bound above.
FLOAT32 = 1e-7
# Round-trip of mesh coordinates through binary STL/PLY (float32 in mm): 1e-4 mm is ~ulp
# at 100 mm; expressed in metres.
MESH_ROUNDTRIP = 1e-7
# Marching cubes on a voxel mask places the surface within half a voxel of the true boundary;
# label-map round trips use 1 mm voxels, so geometry matches within 0.6 mm.
MARCHING_CUBES = 0.6e-3
# Central finite-difference step for gradient checks (m) and the agreement required: the
# trilinear interpolant is piecewise smooth, away from cell faces the FD is exact to ~1e-6.
FD_STEP = 1e-6
FD_GRADIENT = 1e-3
#: Reported clearances against the exact mesh distance (issue 14), m: a reported value must
#: equal the exact mesh distance at its point to this and no body point may be closer by more.
REPORTED_CLEARANCE = 0.05e-3
#: Exact evaluations agree with the brute-force oracle to round-off (AABB tree vs every face), m.
EXACT_DISTANCE = 1e-9
#: Voxel-native distance of a label map against the closed-form distance of the shape that was
#: voxelised (issue 18), as a fraction of the voxel diagonal. A binary mask cannot say where
#: inside its boundary voxel the surface runs: half a voxel along an axis for a face, half the
#: voxel diagonal at an edge or corner; the Gaussian-smoothed sub-voxel step adds ~0.1 voxel
#: at edges (measured on a sphere, boxes straight and rotated, a capsule: <= 0.56).
VOXEL_SDF_DIAGONALS = 0.6
#: Beyond this many voxel diagonals from the true surface the voxel distance's sign is right.
VOXEL_SIGN_DIAGONALS = 0.5
#: Volume removed by a CSG edit against the closed form (polygonal prism or box), relative:
#: manifold3d's booleans are exact up to float rounding of the intersection vertices.
CSG_VOLUME_REL = 1e-6
#: The opening search answers a standard diameter (1 mm ladder): at most one step above the
#: smallest diameter that works (the issue's acceptance: within 1 mm).
OPENING_SEARCH_MM = 1.0
#: Connectivity lattice of the sealed-target check (tacter_ctrl.anatomy.edits.SEAL_SPACING),
#: mm: an opening within about one lattice step of the body's size may be called either way.
SEAL_LATTICE_MM = 1.0
#: Narrowest distance from the entry line to a derived approach region's edge against the
#: nostril's closed-form radius, mm: the region's edge is the skin label's voxel staircase
#: (half the 0.5 mm skin voxel's diagonal, 0.43 mm) sampled on 0.2 mm region voxels (one
#: voxel, 0.2 mm).
APPROACH_NARROWEST = 0.5 * math.sqrt(3.0) * 0.5 + 0.2
