<?xml version="1.0"?>
<!-- The motion_model node (a lifecycle node) with the installed parameters: the same launch
     as motion_model.launch.py, with the same arguments.
     ros2 launch motion_model_ros motion_model.launch.xml [name:=value ...] -->
<launch>
  <arg name="params_file" default="$(find-pkg-share motion_model_ros)/config/odometry.yaml"
       description="Parameter file of the node (default: the installed odometry.yaml; velocity.yaml and motion_model.yaml are next to it)."/>
  <arg name="namespace" default="" description="Namespace of the node and of its relative topics (e.g. /robot1)."/>
  <arg name="node_name" default="motion_model" description="Name of the node."/>
  <arg name="use_sim_time" default="false" description="Use /clock (a bag played with --clock) instead of the system time."/>
  <arg name="autostart" default="true" description="Configure and activate at start; false: wait for a lifecycle manager."/>
  <arg name="log_level" default="info" description="Log level of the node: debug, info, warn, error or fatal."/>
  <arg name="odom_topic" default="odom" description="Odometry input (nav_msgs/Odometry)."/>
  <arg name="cmd_vel_topic" default="cmd_vel" description="Velocity command input (geometry_msgs/Twist or TwistStamped)."/>
  <arg name="initialpose_topic" default="initialpose" description="Initial pose input (RViz 2D Pose Estimate)."/>
  <arg name="particlecloud_topic" default="particlecloud" description="Particle cloud output (geometry_msgs/PoseArray)."/>
  <arg name="pose_estimate_topic" default="pose_estimate" description="Estimate output (geometry_msgs/PoseWithCovarianceStamped)."/>

  <node pkg="motion_model_ros" exec="motion_model_node" name="$(var node_name)"
        namespace="$(var namespace)" output="screen" emulate_tty="true"
        ros_args="--log-level $(var log_level)">
    <param from="$(var params_file)"/>
    <param name="use_sim_time" value="$(var use_sim_time)"/>
    <param name="autostart" value="$(var autostart)"/>
    <remap from="odom" to="$(var odom_topic)"/>
    <remap from="cmd_vel" to="$(var cmd_vel_topic)"/>
    <remap from="initialpose" to="$(var initialpose_topic)"/>
    <remap from="particlecloud" to="$(var particlecloud_topic)"/>
    <remap from="pose_estimate" to="$(var pose_estimate_topic)"/>
  </node>
</launch>
