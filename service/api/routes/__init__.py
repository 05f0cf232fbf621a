"""The API's routers, one per resource: jobs, artifacts, the viewer page, comparisons, towers,
and the service's own routes."""
