"""Fitting the wall planes (spec 3, 8, 20): RANSAC and least squares per segment, the compiled
pass that gives every point its segment, wall and cell, and the inliers' moments the final
planes and the uncertainty are computed from."""
