"""
Launch the motion_model node (a lifecycle node) with the installed parameters.

``ros2 launch motion_model_ros motion_model.launch.py`` brings it up configured and active
(``autostart:=true``); ``autostart:=false`` leaves it unconfigured for a lifecycle manager.
Every argument is listed by ``ros2 launch motion_model_ros motion_model.launch.py --show-args``;
``motion_model.launch.xml`` is the same launch in XML.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = 'motion_model_ros'

#: (name, default, description) of every argument; the topic ones remap the node's topics.
ARGUMENTS = (
    ('params_file', PathJoinSubstitution([FindPackageShare(PACKAGE), 'config', 'odometry.yaml']),
     ('Parameter file of the node (default: the installed odometry.yaml; velocity.yaml and '
      'motion_model.yaml are next to it).')),
    ('namespace', '', 'Namespace of the node and of its relative topics (e.g. /robot1).'),
    ('node_name', 'motion_model', 'Name of the node.'),
    ('use_sim_time', 'false',
     'Use /clock (a bag played with --clock) instead of the system time.'),
    ('autostart', 'true', 'Configure and activate at start; false: wait for a lifecycle manager.'),
    ('log_level', 'info', 'Log level of the node: debug, info, warn, error or fatal.'),
    ('odom_topic', 'odom', 'Odometry input (nav_msgs/Odometry).'),
    ('cmd_vel_topic', 'cmd_vel', 'Velocity command input (geometry_msgs/Twist or TwistStamped).'),
    ('initialpose_topic', 'initialpose', 'Initial pose input (RViz 2D Pose Estimate).'),
    ('particlecloud_topic', 'particlecloud', 'Particle cloud output (geometry_msgs/PoseArray).'),
    ('pose_estimate_topic', 'pose_estimate',
     'Estimate output (geometry_msgs/PoseWithCovarianceStamped).'),
)
#: The node's topic names and the arguments that remap them.
REMAPPED_TOPICS = (('odom', 'odom_topic'), ('cmd_vel', 'cmd_vel_topic'),
                   ('initialpose', 'initialpose_topic'), ('particlecloud', 'particlecloud_topic'),
                   ('pose_estimate', 'pose_estimate_topic'))


def generate_launch_description() -> LaunchDescription:
    """Return the node with the parameter file, sim time, autostart, log level, remappings."""
    declared = [DeclareLaunchArgument(name, default_value=default, description=description)
                for name, default, description in ARGUMENTS]
    node = Node(
        package=PACKAGE,
        executable='motion_model_node',
        name=LaunchConfiguration('node_name'),
        namespace=LaunchConfiguration('namespace'),
        output='screen',
        emulate_tty=True,
        parameters=[
            LaunchConfiguration('params_file'),
            {'use_sim_time': ParameterValue(LaunchConfiguration('use_sim_time'), value_type=bool),
             'autostart': ParameterValue(LaunchConfiguration('autostart'), value_type=bool)},
        ],
        remappings=[(topic, LaunchConfiguration(argument))
                    for topic, argument in REMAPPED_TOPICS],
        ros_arguments=['--log-level', LaunchConfiguration('log_level')],
    )
    return LaunchDescription(declared + [node])
