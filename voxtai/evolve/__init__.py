"""Evolution: batched episodes and fitness, body and controller variation, age-fitness selection,
the ask/tell algorithm over all repetitions, and the run configuration."""
