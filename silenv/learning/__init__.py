"""Learning from the engine: the Gymnasium env, training wrappers, the features extractor, optimisers as
policies, trained policies as trackers, and training."""
