"""Models: the FDN, the IDM, the UPN, their checkpoints and where they run. Inference imports these, never training."""
