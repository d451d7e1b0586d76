"""The robot: its MJCF (`go2_x5.xml`) and the facts every layer reads from it (`constants`)."""
