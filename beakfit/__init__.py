"""beakfit: bird photo -> upper-beak contour -> Gaussian multi-peak fit."""
