"""
Point clouds: what a depth camera sees, turned into graspable objects on a support plane.

``points`` (the cloud type), ``files`` (.npy, .pcd and .ply clouds), ``segmentation`` (workspace
crop, voxel grid, outliers, the support plane and the object clusters, by Open3D),
``completion`` (a closed surface per object: the visible side plus what its fitted quadrics or
its shadow predict), ``planning`` (grasps per object in clutter) and ``synthetic`` (rendered
table scenes with known ground truth, for the demo, tests and benchmarks; its objects laid out
by ``layout`` in the stable poses of ``resting``).
"""
