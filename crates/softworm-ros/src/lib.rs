//! softworm's ROS 2 node (to be written: see the ROS 2 interface in the top-level README).
