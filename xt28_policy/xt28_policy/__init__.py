"""PPO controller of the Xt28: model, training, curriculum, export, evaluation and the policy node."""
