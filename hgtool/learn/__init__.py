"""Learning the control sequence from recordings: dataset, model, training, policy."""
