"""The README, the front door, matches the code: parameter table, commands, files, topics."""

from pathlib import Path
import re
import subprocess
import sys

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / 'README.md').read_text()


def test_parameter_table_is_generated_from_the_code():
    sys.path.insert(0, str(ROOT / 'scripts'))
    try:
        import parameter_table
    finally:
        sys.path.pop(0)
    start = README.index(parameter_table.BEGIN) + len(parameter_table.BEGIN)
    stop = README.index(parameter_table.END)
    assert README[start:stop].strip() == parameter_table.table().strip(), \
        'README parameter table is stale: run scripts/parameter_table.py --update README.md'


def test_the_two_commands_exist_and_ci_calls_the_test_command():
    for script in ('scripts/demo.sh', 'scripts/test.sh'):
        assert f'{script}' in README
        assert (ROOT / script).is_file()
    assert 'scripts/test.sh' in (ROOT / '.ci' / 'run').read_text()


def test_console_scripts_named_in_the_readme_are_installed_entry_points():
    setup = (ROOT / 'setup.py').read_text()
    named = set(re.findall(r'\b(motion_model_[a-z_]+)\b', README))
    commands = {name for name in named if f"'{name} = " in setup}
    assert {'motion_model_node', 'motion_model_replay', 'motion_model_offline',
            'motion_model_sample_bag', 'motion_model_figures'} <= commands


def test_console_scripts_point_at_functions_that_exist():
    # what pip and colcon generate the console scripts from: 'name = module:function'
    setup = (ROOT / 'setup.py').read_text()
    targets = re.findall(r"'(motion_model_[a-z_]+) = ([\w.]+):(\w+)'", setup)
    assert len(targets) == 7
    code = ('import importlib\n' + ''.join(
        f'assert callable(importlib.import_module({module!r}).{function}), {name!r}\n'
        for name, module, function in targets) + 'print("ok")\n')
    result = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == 'ok', result.stderr


def test_files_the_readme_points_to_exist():
    for path in re.findall(r'\(((?:docs|config|benchmarks|scripts|launch)/[^)\s]+)\)', README):
        assert (ROOT / path).exists(), path
    # in code spans, also in the other docs: files and globs of the repository
    for doc in [README] + [p.read_text() for p in sorted((ROOT / 'docs').glob('*.md'))]:
        for path in re.findall(
                r'`(?:[^`]*\s)?((?:config|benchmarks|scripts|launch|test|motion_model_ros)/'
                r'[\w./*]+)', doc):
            assert list(ROOT.glob(path.rstrip('.'))), path


def test_topics_and_service_in_the_readme_are_the_nodes():
    interface = (ROOT / 'motion_model_ros' / 'ros' / 'interface.py').read_text()
    for name in ('odom', 'cmd_vel', 'initialpose', 'particlecloud', 'pose_estimate',
                 '~/reset'):
        assert f'`{name}`' in README
        assert f"'{name}'" in interface, name


def test_core_help_runs():
    # the documented commands start (their --help needs no DDS)
    for module in ('bags.replay', 'bags.sample_bag', 'bags.offline', 'demo'):
        result = subprocess.run([sys.executable, '-m', f'motion_model_ros.{module}', '--help'],
                                cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
