"""Training data from log folders: aligned multi-camera samples, walks, labelled demonstrations, feature caches."""
