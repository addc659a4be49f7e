"""
``motion_model_offline --threads``: reproducible per thread count, no thread left behind.

One thread is the node's sampling; the statistics of the threaded sampler: test/engine.
"""

import threading

from bag_checks import bag_messages, run_cli
import pytest

from motion_model_ros.bags.errors import BagError
from motion_model_ros.bags.offline import OfflinePredictor, run_offline
from motion_model_ros.bags.sample_bag import write_sample_bag
from motion_model_ros.engine.blocks import MIN_THREAD_PARTICLES

#: enough particles for two threads to split them, every odometry message an update
VALUES = {'random_seed': 9, 'num_particles': 2 * MIN_THREAD_PARTICLES + 1,
          'update_min_d': 0.0, 'update_min_a': 0.0, 'max_published_poses': 200}


def _block_threads():
    return [t for t in threading.enumerate() if t.name.startswith('motion-block')]


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    return write_sample_bag(tmp_path_factory.mktemp('threads') / 'bag', duration=2.0,
                            seed=5).path


def test_a_thread_count_gives_the_same_bag_and_one_thread_the_default(bag, tmp_path):
    default = run_offline(bag, tmp_path / 'default', VALUES)
    one = run_offline(bag, tmp_path / 'one', VALUES, threads=1)
    two = run_offline(bag, tmp_path / 'two', VALUES, threads=2)
    run_offline(bag, tmp_path / 'again', VALUES, threads=2)
    assert default.updates == one.updates == two.updates > 50
    assert bag_messages(tmp_path / 'default') == bag_messages(tmp_path / 'one')
    assert bag_messages(tmp_path / 'two') == bag_messages(tmp_path / 'again')
    assert bag_messages(tmp_path / 'two') != bag_messages(tmp_path / 'one')
    assert not _block_threads()


def test_an_abandoned_iteration_stops_the_threads(bag):
    predictor = OfflinePredictor(bag, VALUES, threads=2)
    clouds = predictor.clouds()
    try:
        next(clouds)
        next(clouds)
        assert _block_threads()
    finally:
        clouds.close()
        predictor.close()
    assert not _block_threads()


def test_a_bad_thread_count_is_a_clean_error(bag, tmp_path):
    with pytest.raises(BagError, match='sampler_threads must be an integer >= 1'):
        OfflinePredictor(bag, VALUES, threads=0)
    result = run_cli(bag, tmp_path / 'out', '--threads', '0')
    assert result.returncode == 2 and '--threads: must be an integer >= 1' in result.stderr
    assert 'Traceback' not in result.stderr and not (tmp_path / 'out').exists()


def test_the_cli_runs_on_the_threads_it_is_given(bag, tmp_path):
    args = sum((['-p', f'{name}:={value}'] for name, value in VALUES.items()), [])
    results = [run_cli(bag, tmp_path / name, '--threads', threads, *args)
               for name, threads in (('a', '2'), ('b', '2'), ('c', '1'))]
    assert all(result.returncode == 0 for result in results), results[0].stderr
    assert 'on 2 threads' in results[0].stderr and 'on 1 thread' in results[2].stderr
    assert bag_messages(tmp_path / 'a') == bag_messages(tmp_path / 'b')
    run_offline(bag, tmp_path / 'api', VALUES)  # threads=1
    assert bag_messages(tmp_path / 'c') == bag_messages(tmp_path / 'api')
