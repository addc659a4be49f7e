"""
The README's commands, run as written: every ```bash block is run here or skipped for a reason.

Each block runs in a fresh ``bash`` (as a new shell would) in a temporary folder that has what a
clone has for these commands: ``config/`` and ``.venv`` (a link to the virtual environment of
this test run), with this run's environment (localhost discovery, its domain id). A command
the README runs in a terminal of its own (``motion_model_node``) is started in the background,
awaited until it is up and stopped with Ctrl-C (SIGINT) at the end of the block; it must exit
with 0. ``SKIPPED`` names the blocks that are not run, each with the reason; a block that is
neither run nor skipped fails the listing test, and so does an entry that names no block.
"""

import os
from pathlib import Path
import re
import shutil
import subprocess
import sys
import time
from typing import Dict, List, Tuple

import pytest

REPO = Path(__file__).resolve().parents[1]
README = (REPO / 'README.md').read_text()

# first command of the block -> why it is not run here
SKIPPED: Dict[str, str] = {
    'scripts/demo.sh': 'scripts/test.sh is this test suite; scripts/demo.sh sets up a '
                       'virtual environment from PyPI, then runs the demo, which '
                       'test_demo.py runs',
    'cd ~/ros2_ws/src': 'needs a ROS 2 install (rosdep, colcon, ros2 run); '
                        'test_colcon_build.py builds and starts the package with colcon',
    'ros2 launch motion_model_ros': 'needs ros2 launch (not on PyPI); test_launch_files.py '
                                    'checks the launch files statically (they were run with '
                                    'ros2 launch from a ROS command line built from source)',
    '.venv/bin/python benchmarks/run_all.py': (
        'the full run takes about 6 minutes and rewrites benchmarks/results.md; --quick still '
        'runs the DDS scenarios (shorter): minutes of a loaded machine, too long for a test'),
}
# first command of the block -> files it must have written (relative to its folder)
RUN: Dict[str, Tuple[str, ...]] = {
    'source .venv/bin/activate\nmotion_model_sample_bag': (
        'out/sample/metadata.yaml', 'out/cloud/metadata.yaml', 'out/cloud_offline/metadata.yaml'),
    'source .venv/bin/activate\nmotion_model_calibrate': (
        'out/my_robot_alphas.yaml', 'out/calibration.png'),
}
BACKGROUND = ('motion_model_node',)  # commands the README runs in a terminal of their own
READY = 'particles in frame'  # the node's start-up line

PRELUDE = r'''set -euo pipefail
set -m  # background commands in their own process group, Ctrl-C (SIGINT) reaches them
started=()
wait_until_up() {  # log pid: until the start-up line is in the log, 60 s at most
  for _ in $(seq 600); do
    if grep -q "READY" "$1"; then return 0; fi
    if ! kill -0 "$2" 2>/dev/null; then cat "$1"; echo "exited before it was up" >&2; return 1; fi
    sleep 0.1
  done
  cat "$1"; echo "not up within 60 s" >&2; return 1
}
'''.replace('READY', READY)
EPILOGUE = r'''for pid in "${started[@]}"; do
  kill -INT "$pid"
  code=0; wait "$pid" || code=$?
  if [ "$code" -ne 0 ]; then echo "background command $pid exited with $code" >&2; exit 1; fi
done
'''


def bash_blocks(text: str) -> List[str]:
    """Return the contents of the README's ```bash blocks, in order."""
    return re.findall(r'^```bash\n(.*?)^```', text, re.MULTILINE | re.DOTALL)


def commands(block: str) -> List[str]:
    """Return the block's commands: comments dropped, continued lines joined."""
    joined = re.sub(r'\\\n\s*', ' ', block)
    lines = [line.split('  #')[0].strip() if not line.lstrip().startswith('#') else ''
             for line in joined.splitlines()]
    return [line for line in lines if line]


def key(block: str) -> str:
    """Return the block's first command, with the next one when the first activates a venv."""
    found = commands(block)
    if found[0].startswith('source ') and len(found) > 1:
        return found[0] + '\n' + found[1].split()[0]
    return found[0]


def matches(block: str, listed: str) -> bool:
    return key(block) == listed or key(block).startswith(listed)


def script(block: str) -> str:
    """Return the block as a bash script: background commands started, awaited and stopped."""
    lines = [PRELUDE]
    for number, command in enumerate(commands(block)):
        if command.startswith(BACKGROUND):
            log = f'background_{number}.log'
            lines += [f'{command} > {log} 2>&1 &', 'started+=($!)',
                      f'wait_until_up {log} "${{started[-1]}}"']
        else:
            lines.append(command)
    lines.append(EPILOGUE)
    return '\n'.join(lines)


def test_every_bash_block_is_run_or_skipped_for_a_reason():
    blocks = bash_blocks(README)
    assert len(blocks) >= 5
    unlisted = [key(b) for b in blocks
                if sum(matches(b, listed) for listed in [*SKIPPED, *RUN]) != 1]
    assert not unlisted, f'README blocks neither run nor skipped (or listed twice): {unlisted}'
    for listed in [*SKIPPED, *RUN]:
        assert any(matches(b, listed) for b in blocks), f'{listed!r} names no README block'


def test_the_replay_and_calibration_commands_activate_the_venv():
    # the console scripts are in the virtual environment: each section says to activate it
    for section in ('## Replaying bags', '## Calibrating the alphas'):
        text = README[README.index(section):]
        assert commands(bash_blocks(text)[0])[0] == 'source .venv/bin/activate', section


@pytest.mark.ros
@pytest.mark.slow
def test_readme_blocks_run_as_written(tmp_path):
    if sys.prefix == sys.base_prefix:
        pytest.fail('the README commands need the virtual environment: run scripts/test.sh')
    # a folder like a clone for these commands, shared by the blocks in README order (the
    # calibration works on the bag that the replay block wrote)
    shutil.copytree(REPO / 'config', tmp_path / 'config')
    (tmp_path / '.venv').symlink_to(sys.prefix, target_is_directory=True)
    blocks = [b for b in bash_blocks(README) if any(matches(b, listed) for listed in RUN)]
    assert len(blocks) == len(RUN)
    for block in blocks:
        started = time.monotonic()
        result = subprocess.run(['bash', '-c', script(block)], cwd=tmp_path,
                                env=dict(os.environ), stdin=subprocess.DEVNULL,
                                capture_output=True, text=True, timeout=240)
        logs = ''.join(f'\n--- {p.name}\n' + p.read_text()
                       for p in sorted(tmp_path.glob('background_*.log')))
        report = f'block {key(block)!r}:\n{result.stdout}{result.stderr}{logs}'
        assert result.returncode == 0, report
        assert 'Traceback' not in result.stderr + logs, report
        for name in RUN[[listed for listed in RUN if matches(block, listed)][0]]:
            assert (tmp_path / name).is_file(), f'{name} not written; {report}'
        print(f'{key(block)!r}: {time.monotonic() - started:.1f} s')
        for log in tmp_path.glob('background_*.log'):
            log.unlink()


def test_python_blocks_run():
    for block in re.findall(r'^```python\n(.*?)^```', README, re.MULTILINE | re.DOTALL):
        result = subprocess.run([sys.executable, '-c', block], capture_output=True, text=True,
                                timeout=120)
        assert result.returncode == 0, result.stderr


def test_no_committed_file_names_a_folder_of_one_machine():
    # paths are relative to the clone, ../shared or the temp dir; system interfaces like
    # /dev/shm, /proc and a script's interpreter line are not folders of a machine
    machine_path = re.compile(r'(?<![\w.~-])/(?:work|home|root|tmp|opt|usr|mnt|srv|var|Users)/')
    listed = subprocess.run(['git', 'ls-files', '-z'], cwd=REPO, capture_output=True,
                            check=True).stdout.decode().split('\0')
    found = []
    for name in listed:
        path = REPO / name
        if not name or not path.is_file() or path.suffix in ('.png', '.db3', '.mcap'):
            continue
        for number, line in enumerate(path.read_text(errors='replace').splitlines(), 1):
            if not line.startswith('#!') and machine_path.search(line):
                found.append(f'{name}:{number}: {line.strip()}')
    assert not found, '\n'.join(found)
