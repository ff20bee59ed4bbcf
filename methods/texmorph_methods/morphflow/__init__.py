"""MorphFlow-like: the optimal-transport morph of Tsai et al. (ECCV 2022) on texmorph's fitted Gaussians."""
