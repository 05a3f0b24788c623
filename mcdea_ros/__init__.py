"""ROS 2 layer of the MCDEA simulator: nodes that only wire ROS to ``mcdea_sim``."""
