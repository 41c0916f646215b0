"""Building a place map, once per set of logs: labels from the pixel IDM, places by appearance,
depth from the rig, bridges verified. What runs at every step (learning/nav/) never imports this."""
