"""Run directories on disk: logs, genomes, data-only checkpoints, exact resume, one writer."""
