"""robot_link"""
