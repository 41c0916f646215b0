"""Conversion: ROS bags to legnav logs and back (`bags`, `bag_import`), GNM datasets
(`gnm`) and LeRobot v3.0 datasets (`lerobot_export`, `lerobot_import`, `lerobot_format`)
both ways; `dataset_io` holds what the dataset formats share."""
