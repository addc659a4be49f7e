"""
The soak script's smoke mode: ``scripts/soak.py --minutes 0.5``, checked from its JSON.

The real soak (10 minutes at 50 Hz with 100 000 particles) is run by hand and its figures are
in docs/reliability.md; this keeps the script working and the node's behaviour over half a
minute honest: up throughout, only finite clouds of the right size, nearly every message an
update, bounded latency and memory, every bad message counted and each kind logged once per
throttle period.
"""

import json
import os
import re
import subprocess
import sys

import pytest
from ros_harness import REPO

pytestmark = [pytest.mark.ros, pytest.mark.slow]

MINUTES = 0.5
RATE = 20.0


def test_soak_smoke(tmp_path):
    output = tmp_path / 'soak.json'
    run = subprocess.run(
        [sys.executable, str(REPO / 'scripts' / 'soak.py'), '--minutes', str(MINUTES),
         '--rate', str(RATE), '--particles', '20000', '--warmup', '2', '--bad-every', '10',
         '--json', str(output), '--quiet'],
        cwd=str(REPO), stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=180,
        # the script's node log and ROS logs go to its temp dir: here, the test's
        env=dict(os.environ, TMPDIR=str(tmp_path), ROS_LOG_DIR=str(tmp_path / 'ros_log')))
    assert run.returncode == 0, run.stdout + run.stderr
    figures = json.loads(output.read_text())
    print('\n' + run.stdout)
    assert figures['node_alive_throughout'] and figures['node_exit_code'] == 0
    assert not figures['node_traceback']
    assert figures['clouds_bad'] == 0
    assert figures['duration_s'] >= 60 * MINUTES - 1.0
    good = figures['messages_good']
    assert good >= 0.8 * RATE * 60 * MINUTES
    assert figures['updates_done'] >= 0.95 * good  # 20 Hz of 20 000 particles is easy
    assert figures['measured_updates'] >= 0.9 * figures['measured_messages']
    assert figures['latency_ms']['p50'] < 100.0
    rss = figures['rss_mib']
    assert rss['end'] - rss['start'] < 20.0, figures['rss_samples']
    warnings = figures['node_warnings']
    assert sum(figures['bad_kinds'].values()) == figures['messages_bad'] > 0
    for kind, sent in [('non_finite_odometry_pose', 'nan_pose'),
                       ('invalid_quaternion', 'zero_quaternion'),
                       ('malformed_message', 'truncated_cdr'),
                       ('odometry_pose_out_of_range', 'out_of_range_pose')]:
        count = figures['bad_kinds'][sent]  # each counted (best effort may lose a few)
        assert 0.8 * count <= warnings.get(kind, 0) <= count, (kind, warnings)
    log = open(figures['node_log']).read()
    for kind in warnings:
        lines = re.findall(r'\[' + kind + r'; ', log)
        assert 1 <= len(lines) <= 1 + 60 * MINUTES // 10 + 1, (kind, lines)
        assert len(re.findall(r'\[' + kind + '; further', log)) == 1
