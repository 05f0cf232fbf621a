"""The comparison's tuning, declared once (spec 15): what the CLI's options, the API's
request and the comparison itself take as defaults. Plain data: no numpy, so that the
command line and the API read it without the analysis's heavy modules."""

# the cloud-to-cloud distances are truncated here by default (spec 15: 5 cm, the paper's)
THRESHOLD_M = 0.05
# a patch of significant change of at least this area becomes a BCF topic (spec 15's default:
# about a 0.7 m square, larger than a stone and than the cylinders' overlap)
MIN_PATCH_M2 = 0.5
