"""The bench's ROS 2 nodes: one module per box, each a `ros2 run piezo_bench NAME` executable."""
