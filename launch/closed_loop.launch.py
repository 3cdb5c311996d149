"""The closed loop of egeso_smc_ros: plant simulator, observer, controller, reference generator.

    ros2 launch egeso_smc_ros closed_loop.launch.py scenario:=slfm controller:=proposed \\
        timing:=lockstep duration:=14.0 namespace:=arm1

Same nodes and the same parameter file (config/ros/<scenario>.yaml) as
`python -m egeso_smc_ros.bringup`; the launch arguments override its shared entries, and
`params_file:=FILE` replaces the file. `bag:=FOLDER` adds the recorder writing that bag (the
simulator then waits for it before the first sample).
"""

from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from launch import LaunchDescription

NODES = ("plant_simulator", "observer", "controller", "reference_generator")


def generate_launch_description() -> LaunchDescription:
    params_file = LaunchConfiguration("params_file")
    bag = LaunchConfiguration("bag")
    shared = {
        "scenario": LaunchConfiguration("scenario"),
        "controller": LaunchConfiguration("controller"),
        "timing": LaunchConfiguration("timing"),
    }
    nodes = []
    for name in NODES:
        parameters = [params_file, shared]
        if name == "plant_simulator":
            parameters.append(
                {
                    "duration": ParameterValue(LaunchConfiguration("duration"), value_type=float),
                    # Wait for the recorder's ground_truth subscription when there is one.
                    "required_recorders": ParameterValue(
                        PythonExpression(["1.0 if '", bag, "' else 0.0"]), value_type=float
                    ),
                }
            )
        nodes.append(
            Node(
                package="egeso_smc_ros",
                executable=name,
                name=name,
                namespace=LaunchConfiguration("namespace"),
                parameters=parameters,
                output="screen",
                emulate_tty=True,
            )
        )
    nodes.append(
        Node(
            package="egeso_smc_ros",
            executable="recorder",
            name="recorder",
            namespace=LaunchConfiguration("namespace"),
            parameters=[params_file, shared, {"output": bag}],
            condition=IfCondition(PythonExpression(["'", bag, "' != ''"])),
            output="screen",
            emulate_tty=True,
        )
    )
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "scenario",
                default_value="slfm",
                description="slfm, example1 or example2 (config/ros/<scenario>.yaml)",
            ),
            DeclareLaunchArgument(
                "params_file",
                # Concatenated substitutions: share/egeso_smc_ros/config/ros/<scenario>.yaml
                default_value=[
                    FindPackageShare("egeso_smc_ros"),
                    "/config/ros/",
                    LaunchConfiguration("scenario"),
                    ".yaml",
                ],
                description="ROS parameter file of the four nodes",
            ),
            DeclareLaunchArgument(
                "controller", default_value="proposed", description="proposed, gesobc, egesobc or lesosmc"
            ),
            DeclareLaunchArgument("timing", default_value="lockstep", description="lockstep or realtime"),
            DeclareLaunchArgument(
                "duration", default_value="0.0", description="run length [s]; 0 runs until stopped"
            ),
            DeclareLaunchArgument("namespace", default_value="", description="namespace of the four nodes"),
            DeclareLaunchArgument(
                "bag", default_value="", description="record the run into this bag folder ('' = no recorder)"
            ),
            *nodes,
        ]
    )
