"""Starts the node graph of slosh_bringup/config/graph.yaml as separate processes and stops
them again, each by its pid."""
from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import time

import yaml

from benchlib.env import INSTALL, ROOT, ros_env


def share(package):
    return INSTALL / package / 'share' / package


def config_path(package, file):
    return share(package) / 'config' / file


def load_graph():
    return yaml.safe_load(config_path('slosh_bringup', 'graph.yaml').read_text())


def graph_environment():
    """The graph's process environment (graph.yaml ``environment``: the DDS transport); a value
    set in this process's environment wins, as in the launch file."""
    environment = load_graph().get('environment') or {}
    return {k: os.environ.get(k, str(v)) for k, v in environment.items()}


@dataclass
class NodeSpec:
    name: str
    package: str
    executable: str
    param_files: list
    overrides: dict = field(default_factory=dict)
    remaps: dict = field(default_factory=dict)   # topic remaps {from: to}, e.g. for fault injection

    def command(self, override_dir=None):
        """The command line. Overrides go into a node-specific params file loaded last: a `-p`
        override is a wildcard (/**) entry, which node-specific keys of the config files beat."""
        exe = INSTALL / self.package / 'lib' / self.package / self.executable
        cmd = [str(exe), '--ros-args', '-r', f'__node:={self.name}']
        for src, dst in self.remaps.items():
            cmd += ['-r', f'{src}:={dst}']
        for p in self.param_files:
            cmd += ['--params-file', str(p)]
        if self.overrides:
            cmd += ['--params-file', str(self.overrides_file(override_dir))]
        return cmd

    def overrides_file(self, override_dir):
        return params_file(override_dir, self.name, self.overrides)


def params_file(directory, name, params):
    """Writes ``params`` as a params file keyed by node ``name`` in ``directory``; its path."""
    if directory is None:
        raise ValueError('overrides need a directory for their params file')
    path = Path(directory) / f'{name}.overrides.yaml'
    path.write_text(yaml.safe_dump({name: {'ros__parameters': params}}))
    return path


@dataclass
class ExtraNode:
    """A node the bench adds to a container (not one of graph.yaml's), e.g. its recorder:
    ``entry`` as node_container takes it (a module path), its name and parameters."""
    entry: str
    name: str
    params: dict = field(default_factory=dict)


@dataclass
class ContainerSpec:
    """A process group of graph.yaml (``process_groups``) run as one slosh_common node_container:
    its member nodes in one process and one executor (and the bench's ``extras`` after them)."""
    name: str
    members: list                 # NodeSpec
    extras: list = field(default_factory=list)    # ExtraNode

    def command(self, override_dir=None):
        """The container's command line. The members' files keep each node's order: the shared
        file, the nodes' own files (keyed by node name), the simulation or rig files, overrides."""
        remapped = [m.name for m in self.members if m.remaps]
        if remapped:
            raise ValueError(f'process group {self.name}: {", ".join(remapped)} remap topics, '
                             'which a container would apply to all its nodes; run them alone')
        exe = INSTALL / 'slosh_common' / 'lib' / 'slosh_common' / 'node_container'
        cmd = [str(exe)] + [f'{m.package}/{m.executable}:{m.name}' for m in self.members]
        cmd += [f'{x.entry}:{x.name}' for x in self.extras]
        files = []
        # shared | own | simulation or rig file(s), stage by stage, as NodeSpec loads them
        for stage in range(max(len(m.param_files) for m in self.members)):
            for m in self.members:
                if stage < len(m.param_files) and m.param_files[stage] not in files:
                    files.append(m.param_files[stage])
        cmd.append('--ros-args')
        for path in files:
            cmd += ['--params-file', str(path)]
        for name, params in ([(m.name, m.overrides) for m in self.members]
                             + [(x.name, x.params) for x in self.extras]):
            if params:
                cmd += ['--params-file', str(params_file(override_dir, name, params))]
        return cmd


def compose(specs, groups):
    """``specs`` with the members of each process group replaced by one ContainerSpec (at the
    place of its first member); ``groups``: {group name: [node names]}."""
    member_of = {n: g for g, names in (groups or {}).items() for n in names}
    out, containers = [], {}
    for spec in specs:
        group = member_of.get(spec.name)
        if group is None:
            out.append(spec)
        elif group in containers:
            containers[group].members.append(spec)
        else:
            containers[group] = ContainerSpec(group, [spec])
            out.append(containers[group])
    return out


def free_udp_ports(count):
    """Ports free on loopback now, so that parallel runs (tests, CI, a graph that is `up`) don't
    share the wire."""
    import socket
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
    try:
        for sock in socks:
            sock.bind(('127.0.0.1', 0))
        return [sock.getsockname()[1] for sock in socks]
    finally:
        for sock in socks:
            sock.close()


def wire_overrides(ports=None):
    """Parameter overrides that put rig_sim, force_sensor and command_bridge on the given
    (load cells, setpoints, feedback) UDP ports."""
    cells, setpoints, feedback = ports or free_udp_ports(3)
    return {
        'rig_sim': {'load_cell_port': cells, 'setpoint_port': setpoints, 'feedback_port': feedback},
        'force_sensor': {'bind_port': cells},
        'command_bridge': {'rig_port': setpoints, 'feedback_port': feedback},
    }


def merge_overrides(*dicts):
    out = {}
    for d in dicts:
        for node, params in (d or {}).items():
            out.setdefault(node, {}).update(params)
    return out


def node_specs(use_sim=True, experiment=True, overrides=None, only=None, remaps=None,
               composed=False, sim_clock=False):
    """The graph's nodes with their parameter files; overrides: {node name or '*': {param: value}},
    remaps: {node name: {topic: new topic}}. ``composed``: the nodes of each of graph.yaml's
    ``process_groups`` as one ContainerSpec (one process) instead of one process each.
    ``sim_clock``: the simulation runs in simulated time (lockstep), so without the wall-clock
    file's looser time-outs: the nodes keep the rig's."""
    remaps = remaps or {}
    graph = load_graph()
    overrides = overrides or {}
    shared = config_path(**graph['shared_params'])
    mode_files = ([config_path(**graph['sim_params'])]
                  + ([] if sim_clock else [config_path(**graph['sim_wall_clock_params'])])
                  if use_sim else [config_path(**graph['hardware_params'])])
    specs = []
    for spec in graph['nodes']:
        if spec.get('sim_only') and not use_sim:
            continue
        if spec.get('experiment') and not experiment:
            continue
        if only is not None and spec['name'] not in only:
            continue
        # shared, the node's own file, the simulation or rig file; overrides come last
        files = [shared, config_path(spec['package'], spec['name'] + '.yaml'), *mode_files]
        params = dict(overrides.get('*', {}))
        params.update(overrides.get(spec['name'], {}))
        specs.append(NodeSpec(spec['name'], spec['package'], spec['executable'], files, params,
                              dict(remaps.get(spec['name'], {}))))
    return compose(specs, graph.get('process_groups')) if composed else specs


def node_names(specs):
    """The node names of process specs (a container's members in its place)."""
    return [m.name for s in specs for m in getattr(s, 'members', [s])]


class ProcessGroup:
    """Processes of one run: started with the run's environment, logs in log_dir, stopped by pid."""

    def __init__(self, domain_id, log_dir, extra_env=None):
        self.domain_id = domain_id
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = ros_env(domain_id, {**graph_environment(), **(extra_env or {})})
        self.procs = {}

    def start(self, name, cmd):
        log = open(self.log_dir / f'{name}.log', 'wb')
        proc = subprocess.Popen(cmd, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, cwd=str(ROOT), start_new_session=True)
        log.close()
        self.procs[name] = proc
        return proc

    def start_nodes(self, specs):
        for spec in specs:
            self.start(spec.name, spec.command(self.log_dir))

    def dead(self):
        """Names of processes that have exited, with their return codes."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def stop(self, name=None, timeout=5.0):
        names = [name] if name else list(self.procs)
        for n in names:
            p = self.procs[n]
            if p.poll() is None:
                _signal_group(p, signal.SIGINT)
        deadline = time.monotonic() + timeout
        for n in names:
            p = self.procs[n]
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _signal_group(p, signal.SIGTERM)
                try:
                    p.wait(2.0)
                except subprocess.TimeoutExpired:
                    _signal_group(p, signal.SIGKILL)
                    p.wait()
        return {n: self.procs[n].returncode for n in names}

    def pids(self):
        return {n: p.pid for n, p in self.procs.items()}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def _signal_group(proc, sig):
    # each process leads its own session: the ros_wheels bootstrap re-execs in place (same pid),
    # so the pid is the node; the group catches anything it spawned
    try:
        os.killpg(proc.pid, sig)
    except ProcessLookupError:
        pass
