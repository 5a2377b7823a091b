"""Target sources: synthetic sequences and their noise, recorded motion (BVH, Leap Motion), mask folders, video."""
