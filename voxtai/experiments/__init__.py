"""The paper's experiments beyond one run: transfer studies, and launchers that spread repetition
groups and transfer slices over processes or machines (local, Ray, SLURM)."""
