"""The object-frame candidate stage: graspable regions, postures, one pose evaluation, scores."""
