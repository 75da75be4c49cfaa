"""Control: observations from the batched state, the paper's MLP controllers as flat genomes, and
the torch bridge that turns state into actions for the whole batch once per control step."""
