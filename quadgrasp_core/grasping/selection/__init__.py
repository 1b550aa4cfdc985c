"""The request-frame selection stage: checks of the scene, weight, ranking, distinct grasps."""
