"""Replay: logs in rerun (native viewer, web viewer, .rrd). Reading logs is the log core's
(`legnav.log`); conversion to and from ROS bags, GNM and LeRobot is `legnav.convert`'s."""
