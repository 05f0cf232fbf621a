"""Two analyses of one tower compared (spec 15): the differences of every quantity with their
sigmas and significance, the clouds' distances, and a tower's history over its epochs."""
