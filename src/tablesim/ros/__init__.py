"""ROS 2 interop: MCAP recordings with ROS 2 messages (:mod:`tablesim.ros.mcap`, needs ``tablesim[ros]``) and a
thin rclpy node (:mod:`tablesim.ros.node`, where ROS 2 is installed), both on the pure message builders of
:mod:`tablesim.ros.messages` (schemas in :mod:`tablesim.ros.definitions`, tablesim objects to frames in
:mod:`tablesim.ros.sources`)."""
