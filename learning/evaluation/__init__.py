"""Evaluation: navigation episodes in the sim, model metrics and fast feature proxies."""
