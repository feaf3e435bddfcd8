"""Chapters 11.7, 12 and 16: the simulator core - the sampled-data closed loop and its plant
additions, step and tracking metrics, the moving platform's path, the landing logic and the
platform estimators. The studies that fly it are in `quadmodel.studies`."""
