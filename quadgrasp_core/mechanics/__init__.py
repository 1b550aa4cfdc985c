"""Contact and grasp mechanics: pad contact patches, wrench spaces, epsilon, holding forces."""
