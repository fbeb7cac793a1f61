"""Soft-DTW: the metric and its C kernel, barycenters, k-means, the F1 score of a clustering."""
