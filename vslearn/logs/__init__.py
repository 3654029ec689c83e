"""Reading and writing every file vslearn touches: MCAP logs, ROS bags, image folders,
Parquet feature tables and JSON/npz artifacts."""
