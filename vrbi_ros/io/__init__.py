"""Adapters to the outside: ROS message conversion, MCAP recording and reading, Rerun views."""
