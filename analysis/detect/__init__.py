"""Finding the tower and its segments (spec 1, 2, 6, 20): surface patches, the regular polygon
of each height band and their stack (the tower), planes that are not walls, the segments'
breaks and transitions, and where the walls end."""
