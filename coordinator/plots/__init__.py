"""Pictures of a campaign: posteriors, clustering and the system validation (matplotlib)."""
