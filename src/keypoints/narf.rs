//! NARF keypoints on a range image, as PCL's `NarfKeypoint` (ALGORITHMS.md §4.1).
