"""The one-tower formulas of the paper (spec 4-14), written plainly, one step per module: the
reference that the synthetic truth computes with and that the tests compare the production
path (:mod:`analysis.derive`, batched over replicates) with. The analysis itself never
imports them."""
