"""Intention estimation on live streams: the streaming estimator, safety-layer queries and
the ROS 2 node."""
