"""ROS bags: reading them (``read``), the dataset cache built from them and its adapter
(``cache``), and streaming them as a robot receives them (``live``)."""
