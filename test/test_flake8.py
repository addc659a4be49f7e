# Copyright 2017 Open Source Robotics Foundation, Inc.
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

from pathlib import Path
import subprocess
import sys

import pytest

# ament_flake8 in a fresh interpreter: flake8 forks its worker pool, and workers forked from
# this test process (rclpy, DDS and numpy threads of earlier tests) can crash in their garbage
# collector and leave the pool waiting for ever.
_RUN = '''
import sys
from ament_flake8.main import main_with_errors
rc, errors = main_with_errors(argv=[])
print('\\n'.join(errors))
sys.exit(rc)
'''


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    result = subprocess.run([sys.executable, '-c', _RUN], cwd=Path(__file__).resolve().parents[1],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, \
        'Found code style errors / warnings:\n' + result.stdout + result.stderr
