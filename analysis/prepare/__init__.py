"""Pre-processing (spec 2): the cloud read block by block into a voxel grid of centroids
(:mod:`analysis.prepare.voxel`), the gross outliers removed, and the local origin that every
later step works about (:mod:`analysis.prepare.preprocess`)."""
