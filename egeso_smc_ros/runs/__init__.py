"""Runs of the closed loop over ROS and what they leave: starting the nodes in a process layout
(``closed_loop``), one run as sample arrays (``loop_run``), rosbag2 bags (``bag``) and the
paper's indices and tables from bags (``analysis``). No rclpy at import."""
