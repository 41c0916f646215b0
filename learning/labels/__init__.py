"""Action labels for human demonstrations: the IDM, optical flow and the labelling GUI."""
