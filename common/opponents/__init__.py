"""The Clusterer, without the bus: game logs, the partition, defending distributions,
distances between teams, hierarchical clustering and the clusters file."""
