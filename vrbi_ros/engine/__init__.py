"""The physics engine: records, track-bridge elements, vehicles, coupling, integration,
safety indices and studies.  Imports numpy and scipy only (and PyYAML for configuration);
never rclpy, mcap or rerun, so that it runs and is tested without ROS.
"""
