"""optimize: desirability optimum of the response models and its verification."""
