"""Replay: logs in rerun (native viewer, web viewer, .rrd), and conversion to and from ROS bags,
GNM and LeRobot datasets. Reading logs is the log core's (`legnav.schemas.log`)."""
