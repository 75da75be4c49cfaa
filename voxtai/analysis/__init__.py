"""Reading results back: run and transfer data, the statistics report, the paper's figures and
gait pictures."""
