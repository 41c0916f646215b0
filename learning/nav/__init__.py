"""Navigation from maps: odometry, a place map built from logs, a localisation filter, the map policy."""
