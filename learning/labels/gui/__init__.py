"""The labelling GUI of the paper (Section V): a local web app over a log and its label sidecar."""
