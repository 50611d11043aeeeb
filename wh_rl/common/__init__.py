"""What every area shares: atomic output files, where the config lives, a run's provenance, how a CLI fails."""
