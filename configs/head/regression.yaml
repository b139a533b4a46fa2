# Deterministic MSE head (BiKC's keypose predictor).
name: regression
