"""Specification of launch/zupt.launch.py and launch/two_feet.launch.py, checked statically.

``launch`` and ``launch_ros`` are not on PyPI (they need a ROS install), so the files are
parsed with ``ast`` instead of executed: zupt.launch.py must start the ``zupt_node``
executable of package ``zupt_ros`` (a console script of setup.py) with the installed
config/zupt.yaml as default parameters file (a launch argument), and remap the node's ``imu``
input to ``imu/data_raw``. two_feet.launch.py starts two of them, ``left_foot`` and
``right_foot``, each with its own remapped IMU topic and world frame, the same parameter file
(keyed ``/**`` so renamed nodes keep their parameters) and only parameter keys of the schema.
setup.py installs both (launch/*.launch.py).
"""

import ast
from pathlib import Path

import pytest

from zupt_ros.core.config import NavConfig

REPO_ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = REPO_ROOT / 'launch' / 'zupt.launch.py'
TWO_FEET_FILE = REPO_ROOT / 'launch' / 'two_feet.launch.py'


@pytest.fixture(scope='module')
def tree():
    return ast.parse(LAUNCH_FILE.read_text(), filename=str(LAUNCH_FILE))


def _constants(tree):
    """Module-level NAME = 'string' assignments."""
    out = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant):
            for target in node.targets:
                if isinstance(target, ast.Name):
                    out[target.id] = node.value.value
    return out


def _calls(tree, name):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and isinstance(n.func, ast.Name) and n.func.id == name]


def _value(node, constants):
    """A literal, a module constant, or ('LaunchConfiguration', name)."""
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, ast.Name) and node.id in constants:
        return constants[node.id]
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and \
            node.func.id == 'LaunchConfiguration':
        return ('LaunchConfiguration', _value(node.args[0], constants))
    if isinstance(node, (ast.List, ast.Tuple)):
        return [_value(e, constants) for e in node.elts]
    return node


def _keywords(call, constants):
    return {k.arg: _value(k.value, constants) for k in call.keywords}


def _launch_arguments(tree, constants):
    """{name: default_value node or literal} of every DeclareLaunchArgument."""
    out = {}
    for call in _calls(tree, 'DeclareLaunchArgument'):
        name = _value(call.args[0], constants)
        kw = {k.arg: k.value for k in call.keywords}
        out[name] = kw.get('default_value')
    return out


def _console_scripts():
    """Names -> targets of setup.py's CONSOLE_SCRIPTS list (parsed, not executed)."""
    setup = ast.parse((REPO_ROOT / 'setup.py').read_text())
    for node in setup.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == 'CONSOLE_SCRIPTS' for t in node.targets):
            specs = [e.value for e in node.value.elts]
            return dict((s.strip() for s in spec.split('=', 1)) for spec in specs)
    raise AssertionError('setup.py defines no CONSOLE_SCRIPTS')


def test_defines_generate_launch_description_and_imports_only_launch_apis(tree):
    """A top-level generate_launch_description(); imports: os, ament_index_python, launch,
    launch_ros only (what a ROS 2 install provides)."""
    functions = [n.name for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert 'generate_launch_description' in functions
    modules = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            modules.update(a.name.split('.')[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            modules.add(node.module.split('.')[0])
    assert modules <= {'os', 'ament_index_python', 'launch', 'launch_ros'}
    assert {'launch', 'launch_ros', 'ament_index_python'} <= modules


def test_starts_zupt_node_of_zupt_ros_which_is_a_console_script(tree):
    """Exactly one Node action: package zupt_ros, executable zupt_node, node name zupt_node
    (the key of config/zupt.yaml); setup.py installs that executable (zupt_ros.ros.node:main)."""
    constants = _constants(tree)
    nodes = _calls(tree, 'Node')
    assert len(nodes) == 1
    kw = _keywords(nodes[0], constants)
    assert kw['package'] == 'zupt_ros'
    assert kw['executable'] == 'zupt_node'
    assert kw['name'] == 'zupt_node'
    assert _console_scripts()['zupt_node'] == 'zupt_ros.ros.node:main'
    assert (REPO_ROOT / 'zupt_ros' / 'ros' / 'node.py').is_file()


def test_remaps_imu_to_imu_data_raw_via_a_launch_argument(tree):
    """remappings=[('imu', LaunchConfiguration('imu_topic'))] with imu_topic defaulting to
    'imu/data_raw' (REP-145 raw IMU topic)."""
    constants = _constants(tree)
    kw = _keywords(_calls(tree, 'Node')[0], constants)
    assert kw['remappings'] == [['imu', ('LaunchConfiguration', 'imu_topic')]]
    default = _launch_arguments(tree, constants)['imu_topic']
    assert _value(default, constants) == 'imu/data_raw'


def test_parameters_come_from_a_params_file_argument_defaulting_to_installed_config(tree):
    """parameters=[LaunchConfiguration('params_file')]; params_file defaults to
    os.path.join(get_package_share_directory('zupt_ros'), 'config', 'zupt.yaml'), a file
    that exists in config/ (setup.py installs config/*.yaml to share/zupt_ros/config) and is a
    valid configuration keyed /** (every node name)."""
    constants = _constants(tree)
    kw = _keywords(_calls(tree, 'Node')[0], constants)
    assert kw['parameters'] == [('LaunchConfiguration', 'params_file')]
    default = _launch_arguments(tree, constants)['params_file']
    # Follow a local variable to its assignment inside generate_launch_description.
    if isinstance(default, ast.Name):
        assigns = [n for n in ast.walk(tree) if isinstance(n, ast.Assign)
                   and any(isinstance(t, ast.Name) and t.id == default.id for t in n.targets)]
        assert len(assigns) == 1
        default = assigns[0].value
    assert isinstance(default, ast.Call) and ast.unparse(default.func) == 'os.path.join'
    share, *parts = default.args
    assert ast.unparse(share.func) == 'get_package_share_directory'
    assert _value(share.args[0], constants) == 'zupt_ros'
    rel = Path(*[_value(p, constants) for p in parts])
    assert rel == Path('config', 'zupt.yaml')
    assert (REPO_ROOT / rel).is_file()
    setup_text = (REPO_ROOT / 'setup.py').read_text()
    assert "'share/' + PACKAGE_NAME + '/config', _glob('config/*.yaml')" in setup_text
    import yaml
    tree_yaml = yaml.safe_load((REPO_ROOT / rel).read_text())
    assert list(tree_yaml) == ['/**']
    NavConfig.from_yaml(REPO_ROOT / rel)  # raises ConfigError if invalid


@pytest.fixture(scope='module')
def two_feet():
    return ast.parse(TWO_FEET_FILE.read_text(), filename=str(TWO_FEET_FILE))


def test_two_feet_starts_left_and_right_zupt_nodes_with_their_own_topics_and_frames(two_feet):
    """Two Node actions of executable zupt_node (a console script), named left_foot and
    right_foot; each remaps imu to its own launch argument (defaults
    <foot>/imu/data_raw) and takes the params_file argument then a dict of schema keys giving
    it its own world frame."""
    from zupt_ros.core.config import parameter_schema

    constants = _constants(two_feet)
    functions = [n.name for n in two_feet.body if isinstance(n, ast.FunctionDef)]
    assert 'generate_launch_description' in functions
    args = _launch_arguments(two_feet, constants)
    schema = parameter_schema()
    nodes = [_keywords(n, constants) for n in _calls(two_feet, 'Node')]
    assert [kw['name'] for kw in nodes] == ['left_foot', 'right_foot']
    frames_seen = set()
    for kw, side in zip(nodes, ('left', 'right'), strict=True):
        assert kw['package'] == 'zupt_ros'
        assert kw['executable'] in _console_scripts()
        assert _console_scripts()[kw['executable']] == 'zupt_ros.ros.node:main'
        topic_arg = f'{side}_imu_topic'
        assert kw['remappings'] == [['imu', ('LaunchConfiguration', topic_arg)]]
        assert _value(args[topic_arg], constants) == f'{side}_foot/imu/data_raw'
        params_file, overrides = kw['parameters']
        assert params_file == ('LaunchConfiguration', 'params_file')
        overrides = ast.literal_eval(overrides)
        assert set(overrides) <= set(schema), overrides
        frames_seen.add(overrides['node.world_frame'])
    assert frames_seen == {'left_foot_odom', 'right_foot_odom'}
    assert 'params_file' in args
    assert "_glob('launch/*.launch.py')" in (REPO_ROOT / 'setup.py').read_text()
