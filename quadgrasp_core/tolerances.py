"""
Numeric tolerances of quadgrasp_core, one commented constant each.

Lengths written as fractions are relative to the object's size (the bounding-box diagonal of
the cleaned mesh), so the same value works for a 1 mm part and a 1 m crate.
"""

# Vertices closer than this fraction of the bounding-box diagonal are merged into one
# (duplicate vertices of exported meshes, seams of scans).
MERGE_VERTICES_RELATIVE = 1e-9

# A face whose area is below this fraction of diagonal^2 is degenerate (zero-area sliver or
# collapsed triangle) and is dropped at intake.
DEGENERATE_AREA_RELATIVE = 1e-14

# A connected component is flipped (read as inward-facing) only when its signed volume is below
# minus this fraction of area^1.5 (a sphere gives 0.094; an open flat sheet about 0).
ORIENTATION_VOLUME_RELATIVE = 1e-3

# A connected component is reported as small (a stray fragment) when it has fewer faces than
# this fraction of the mesh's faces (or fewer than MIN_FACES).
SMALL_COMPONENT_FRACTION = 0.01

# A cleaned mesh needs at least this many faces to be decomposed (a tetrahedron).
MIN_FACES = 4

# Largest coordinate magnitude (m) accepted at intake: the pipeline forms products of up to
# five coordinates (face areas and normals: four, the mass properties' second moments: five),
# which overflow float64 from about 1e61 m on (areas from about 1e77); 1e30 leaves room for
# sums over millions of faces. No graspable object comes near it: larger means wrong units.
MAX_COORDINATE = 1e30

# Smallest bounding-box diagonal (m) accepted at intake: below it the fifth powers of the mass
# properties underflow (1e-30 ** 5 = 1e-150 is still far from the 1e-308 of float64).
MIN_MESH_SCALE = 1e-30

# Relative diagonal shift added to a 9x9 moment matrix before its Cholesky factorisation
# (times its largest diagonal entry): regularises exact fits, where the matrix is singular.
CHOLESKY_SHIFT_RELATIVE = 1e-13

# Inverse iteration for the smallest Taubin eigenvalue stops when the Rayleigh quotient
# changes by less than this fraction between two iterations.
EIGEN_RELATIVE_CHANGE = 1e-4

# Inverse iteration gives up after this many iterations and keeps its Rayleigh quotient,
# which is an upper bound of the smallest eigenvalue.
EIGEN_MAX_ITERATIONS = 16

# A fitted quadric is a pair of planes (or a double plane) when the Frobenius norm of the
# adjugate of its 4x4 matrix, divided by the cube of the matrix norm, is below this value,
# computed in the region's own frame (centred on its centroid, unit RMS radius). A cylinder
# strip spanning an angle t reads about t / 5.7 there, so only strips narrower than about
# 0.03 degrees (planar anyway) would be taken for plane pairs; a whole cylinder reads
# about 0.1.
PLANE_PAIR_ADJUGATE = 1e-4

# Geometric zero test of a canonical coefficient: a quadratic term (or a linear one, for
# paraboloids) is zero when it moves the surface by less than this multiple of the fit
# tolerance over the region's extent along that axis.
CANONICAL_ZERO_FACTOR = 1.0

# In the canonical form of a quadric that is not an extrusion, an eigenvalue of its quadratic
# part smaller than this fraction of the largest one is exactly zero (a paraboloid or a
# parabolic cylinder: the linear term along that axis takes its place).
EIGENVALUE_ZERO_RELATIVE = 1e-9

# Newton steps that move a query point onto the quadric before its curvatures are computed.
CURVATURE_NEWTON_STEPS = 2

# Smallest gradient norm (relative to the quadric's scale) accepted when normalising a
# surface normal; below it a point sits on a singular point of the quadric (cone apex).
GRADIENT_EPSILON = 1e-12

# ---- contact, wrenches, quality (mechanics/contact/, vectors.py, wrenches.py, quality.py) ----

# A principal curvature counts as zero in the analytic contact model when the sag it causes
# over the pad's half-diagonal is below this fraction of the indentation (the closed forms of
# strips and planes then apply; the error in area and e_n is of the same relative size).
CONTACT_FLAT_SAG_RELATIVE = 1e-6

# A direction vector shorter than this (its own units) is taken as zero and rejected: the one
# rule of ``vectors.unit_vector3`` (approach, up, gravity, contact and pad normals, pad axes)
# and of the row checks of pad and contact normals. The strictest of the checks it replaced
# (the others refused only the exact zero vector); 1e-12 m is far below any deliberate one.
ZERO_VECTOR_NORM = 1e-12

# A pad's width axis (pad_x) or the principal direction d1 / d2 counts as parallel to the pad
# normal, and cannot span the pad plane, when its unit vector's component in that plane is
# below this.
PAD_AXIS_PARALLEL = 1e-6

# A clipping edge of a contact patch is aligned with a principal direction (the closed forms
# of strips and planes then apply) when |cos| of their angle is within this of 1.
CONTACT_ALIGNED_COSINE = 1e-9

# A preferred tangent is parallel to a contact normal, and cannot make a tangent frame, when
# its component orthogonal to the unit normal is below this (its length units).
TANGENT_PARALLEL = 1e-9

# Distance (in wrench units, dimensionless) by which the origin must lie inside every facet of
# the grasp wrench space to count as force closure; nearer the boundary epsilon is 0.
QUALITY_INSIDE_TOLERANCE = 1e-9

# The L1 epsilon's fast path (``quality._epsilon_of_hull``): a joggled hull ('QJ', which moves
# the points by about 1e-11) whose least facet distance is within this of 0 (wrench units)
# may be a grasp on the force-closure boundary or a degenerate wrench set, so the exact hull
# decides; below -this the origin is outside (not force closure).
QUALITY_JOGGLE_DECIDES_ABOVE = 1e-8
# Joggled facets within this relative distance of the least one are re-fitted exactly through
# their vertices, and the exact least distance must agree with the joggled one within it (the
# joggle moves distances by about 1e-8 relative), else the exact hull decides.
QUALITY_JOGGLE_BAND = 1e-6
# A re-fitted facet plane is a facet when every wrench lies within this (wrench units) on its
# inner side, and its 6 x 7 vertex system has rank 6 (smallest singular value above this
# fraction of the largest).
QUALITY_FACET_TOLERANCE = 1e-9

# ---- planner (grasping/planner.py) ----

# Grasp ranking: qualities are quantised in steps of this fraction of the best quality before
# they are compared, so qualities equal up to round-off (symmetric twin grasps, whose epsilons
# differ by ~1e-16 relative) tie and the stable rule (surface id, candidate index) orders them.
QUALITY_TIE_RELATIVE = 1e-9

# Clustering (thin plates): a union of clusters has its normals along one line when the largest
# eigenvalue of their area-weighted second moment is at least this fraction of its area (a
# sphere reads 1/3, a round tube 1/2, an elliptic tube of aspect 1.8 (shapes.elliptic_bottle)
# 0.71, of aspect 4 0.89; a sector of a round tube above 0.75 faces one way)
PLATE_NORMAL_LINE = 0.75
# ... and covers both sides of a thin plate (and is not merged) when at least this fraction of
# its area faces each way along that line.
PLATE_SIDE_FRACTION = 0.05

# Slack (rad) added to an angle limit (the approach cone), so a grasp exactly on the limit is
# inside it whatever the rounding of arccos/arctan2.
ANGLE_SLACK = 1e-9

# ---- executable grasps (grasping/support.py, approach.py, arrays.py, selection.py) ----

# A 3x3 matrix is accepted as a rotation when every entry of R^T R - I is within this of zero
# (and det R > 0): round-off of poses sent as float32 or composed a few times stays far below.
ROTATION_ORTHONORMAL = 1e-6

# A support-plane normal (a, b, c) shorter than this fraction of the largest coefficient is no
# normal: the plane would lie more than 1e9 times |d| away (a plane at infinity).
PLANE_MIN_RELATIVE_NORMAL = 1e-9

# Slack (m) of the stroke comparison width + 2 clearance <= max_opening, so that a width of
# exactly max_opening - 2 clearance passes despite rounding.
STROKE_SLACK = 1e-12

# Slack of the trace comparison tr(R_a^T R_b) >= 1 + 2 cos(angle) of twins and suppression, so
# that equal orientations match at an angle of 0 despite rounding (about 1e-6 rad at 0,
# 1e-12 rad at 15 deg).
ROTATION_TRACE_SLACK = 1e-12

# Round-off margin of the box cull's chunk tests (``geometry.collision``), times the largest
# coordinate magnitude of the mesh plus that of the box centre, times the 1-norm of the box
# axis: a chunk is skipped, or taken as inside the box, only when its bounds clear the box's
# face planes by more than this, so that the verdict holds for every vertex's outcode as the
# brute-force cull rounds it (whose error is below 20 units of round-off of that product,
# about 2e-15 of it).
CULL_ROUNDOFF_RELATIVE = 1e-12

# Absolute part (m) of that margin: the round-off of products that underflow (each below
# 1e-307) is not relative to their size.
CULL_ROUNDOFF_ABSOLUTE = 1e-300

# ---- point clouds (clouds/planning.py) ----

# A grasp's contact lies on seen surface, and the seen surface is checked to face its pad
# (``planning.facing``), when a cloud point lies within this distance (m) of its pressure
# centroid: the voxel grid (4 mm) leaves a point within its half diagonal (3.5 mm) of any seen
# spot, and depth noise adds about 2 mm at 1 m. Beyond it the nearest seen points belong to
# another face (the top beside a pad on a lying handle: their normals say nothing of the pad's).
FACING_DISTANCE = 0.006
# Radius (m) of the neighbourhoods the normals of that check are estimated on (Open3D's PCA, at
# most 30 points): two voxels, the scale of a pad's contact patch. The segmentation's 12 mm
# reach over the edge of a narrow seen band (the 29 mm flank of a lying glue bottle) and read
# it 30-35 degrees steeper than it is; at 8 mm, 6 of its 10 grasps' seen contacts whose true
# normal lay in the cone read within 32 degrees (docs/clouds.md, "Seen surface faces the pad").
FACING_NORMAL_RADIUS = 0.008
# Slack (degrees) of that check on the friction cone's half-angle: on the seen contacts of
# bench/bench_clouds.py's failing scenes, the normals so estimated read up to 14 degrees more
# than the true mesh's, at most 26 degrees where the truth lay in the cone, away from edges
# and narrow bands.
FACING_SLACK_DEGREES = 10.0
# Seen points whose measured normal lies within this angle (degrees) of perpendicular to a
# pad's push are on a face the pad slides along, not the one it presses (the top of a flat
# object beside a pad on its unseen side: 90 degrees); that check leaves them out.
FACING_EDGE_ON_DEGREES = 20.0
