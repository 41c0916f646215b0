"""Pipelines above learning/ and sim/: `legnav demo` and `legnav experiment paper` run the whole chain."""
