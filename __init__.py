"""legnav: goal-image visual navigation for legged robots, learned from human
demonstrations, on a stack where everything is an MCAP log."""

__version__ = "0.1.0"
