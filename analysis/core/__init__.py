"""What every stage uses: lines, planes, polygons and rotations; the compiled-kernel helpers;
RANSAC plane fitting; the regular polygon of a segment's walls; cubic cells of a point set."""
