"""ros2 launch slosh_bringup bench.launch.py [use_sim:=true] [case:=600L] [controller:=NAME]
                                           [compose:=false]

Starts the graph described in config/graph.yaml, one process per node, each loading the shared
file, its own file, then slosh_bringup/config/sim.yaml and sim_wall_clock.yaml (use_sim:=true;
the launch runs the simulation on the wall clock) or rig_hardware.yaml (use_sim:=false: the
rig's addresses, no rig simulator), then the launch arguments. slosh_sim is
only needed with use_sim:=true. The graph's ``environment``
(DDS transport) is set for every node unless the caller's environment sets it already.
compose:=true runs each of the graph's ``process_groups`` as one slosh_common node_container
process (the same files, in the same order for each node).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, SetEnvironmentVariable
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
import yaml


def _config(package, file):
    return os.path.join(get_package_share_directory(package), 'config', file)


def _nodes(context):
    use_sim = LaunchConfiguration('use_sim').perform(context).lower() in ('1', 'true', 'yes')
    with_experiment = LaunchConfiguration('experiment').perform(context).lower() in ('1', 'true')
    overrides = {'case': LaunchConfiguration('case').perform(context)}
    controller = LaunchConfiguration('controller').perform(context)
    with open(_config('slosh_bringup', 'graph.yaml')) as f:
        graph = yaml.safe_load(f)
    shared = _config(**graph['shared_params'])
    mode_files = ([_config(**graph['sim_params']), _config(**graph['sim_wall_clock_params'])]
                  if use_sim else [_config(**graph['hardware_params'])])
    composed = LaunchConfiguration('compose').perform(context).lower() in ('1', 'true', 'yes')
    actions = [SetEnvironmentVariable(k, os.environ.get(k, str(v)))
               for k, v in (graph.get('environment') or {}).items()]
    member_of = {n: g for g, names in (graph.get('process_groups') or {}).items()
                 for n in names} if composed else {}
    groups = {}
    for spec in graph['nodes']:
        if spec.get('sim_only') and not use_sim:
            continue
        if spec.get('experiment') and not with_experiment:
            continue
        own = _config(spec['package'], spec['name'] + '.yaml')
        extra = [{'controller': controller}] if spec['name'] == 'slosh_controller' and controller \
            else []
        if spec['name'] in member_of:
            groups.setdefault(member_of[spec['name']], []).append((spec, own, extra))
            continue
        actions.append(Node(package=spec['package'], executable=spec['executable'],
                            name=spec['name'], output='screen',
                            parameters=[shared, own, *mode_files, overrides] + extra))
    for members in groups.values():
        # no name: it would rename every node of the container; each member is named by its entry
        # (a /** override such as controller reaches only the node that declares it)
        actions.append(Node(
            package='slosh_common', executable='node_container', output='screen',
            arguments=[f'{s["package"]}/{s["executable"]}:{s["name"]}' for s, _, _ in members],
            parameters=[shared] + [own for _, own, _ in members] + [*mode_files, overrides]
            + [e for _, _, extra in members for e in extra]))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('use_sim', default_value='true',
                              description='start the rig simulator instead of talking to the rig'),
        DeclareLaunchArgument('case', default_value='600L', description='plant case name'),
        DeclareLaunchArgument('controller', default_value='',
                              description='controller file name or path (default: node config)'),
        DeclareLaunchArgument('compose', default_value='false',
                              description="run graph.yaml's process_groups as one process each"),
        DeclareLaunchArgument('experiment', default_value='false',
                              description='also start the experiment sequencer'),
        OpaqueFunction(function=_nodes),
    ])
