"""A run of one job, as a worker holds it: the lease holder, the forked child that works, its
plug-ins (an analysis, a comparison), the run folders' layout, and the sweep of what no job
uses."""
