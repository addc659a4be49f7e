"""The one bag writer: a complete bag has rosbag2's file names, an incomplete one none at all."""

import pytest
import yaml

from motion_model_ros.bags.errors import BagError
from motion_model_ros.bags.open import open_bag
from motion_model_ros.bags.qos import offered_qos
from motion_model_ros.bags.write import (BagExistsError, BagWriter, STORAGES, StorageError,
                                         ThreadedBagWriter, TopicSpec)

EXTENSION = {'sqlite3': '.db3', 'mcap': '.mcap'}
# a std_msgs/String 'hi' in CDR (little endian): header, length 3, 'hi\0'
HELLO = b'\x00\x01\x00\x00\x03\x00\x00\x00hi\x00'
TOPICS = [TopicSpec('/chatter', 'std_msgs/msg/String', offered_qos(10, reliable=True)),
          TopicSpec('/mystery', 'mystery_msgs/msg/Widget', offered_qos(1, reliable=False))]


def _messages(path):
    reader = open_bag(path)
    try:
        return [(conn.topic, stamp, bytes(data)) for conn, stamp, data in reader.messages()]
    finally:
        reader.close()


@pytest.mark.parametrize('threaded', [False, True], ids=['writer', 'threaded'])
@pytest.mark.parametrize('storage', STORAGES)
def test_complete_bag_has_rosbag2_names_and_reads_back(tmp_path, storage, threaded):
    out = tmp_path / 'run7'
    writer = (ThreadedBagWriter if threaded else BagWriter)(out, TOPICS, storage)
    partial = [p.name for p in tmp_path.iterdir()]
    assert partial == [f'.run7.partial-{__import__("os").getpid()}']  # hidden while written
    writer.write(0, 1_000, HELLO)
    writer.write(1, 2_000, b'\x00\x01\x00\x00')
    assert writer.close() == out
    data_file = f'run7_0{EXTENSION[storage]}'
    assert [p.name for p in tmp_path.iterdir()] == ['run7']  # nothing else left behind
    assert sorted(p.name for p in out.iterdir()) == sorted([data_file, 'metadata.yaml'])
    info = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert info['relative_file_paths'] == [data_file]
    assert [f['path'] for f in info['files']] == [data_file]
    assert info['storage_identifier'] == storage
    assert info['message_count'] == 2
    assert _messages(out) == [('/chatter', 1_000, HELLO), ('/mystery', 2_000,
                                                           b'\x00\x01\x00\x00')]


@pytest.mark.parametrize('threaded', [False, True], ids=['writer', 'threaded'])
def test_an_aborted_bag_leaves_nothing(tmp_path, threaded):
    writer = (ThreadedBagWriter if threaded else BagWriter)(tmp_path / 'gone', TOPICS)
    writer.write(0, 1, HELLO)
    writer.abort()
    assert list(tmp_path.iterdir()) == []


def test_an_exception_inside_the_context_aborts(tmp_path):
    with pytest.raises(RuntimeError), BagWriter(tmp_path / 'gone', TOPICS) as writer:
        writer.write(0, 1, HELLO)
        raise RuntimeError('boom')
    assert list(tmp_path.iterdir()) == []


def test_overwrite_replaces_only_a_bag_and_only_when_complete(tmp_path):
    out = tmp_path / 'bag'
    with BagWriter(out, TOPICS, 'mcap') as writer:
        writer.write(0, 5, HELLO)
    with pytest.raises(BagExistsError, match=r'already exists \(use --overwrite\)'):
        BagWriter(out, TOPICS)
    writer = BagWriter(out, TOPICS, 'sqlite3', overwrite=True)
    writer.write(0, 6, HELLO)
    assert (out / 'bag_0.mcap').exists()  # the old bag stays until the new one is complete
    writer.close()
    assert sorted(p.name for p in out.iterdir()) == ['bag_0.db3', 'metadata.yaml']
    assert _messages(out) == [('/chatter', 6, HELLO)]
    precious = tmp_path / 'notes'
    precious.mkdir()
    (precious / 'todo.txt').write_text('keep me')
    with pytest.raises(BagExistsError, match='not a rosbag2 directory'):
        BagWriter(precious, TOPICS, overwrite=True)
    assert (precious / 'todo.txt').read_text() == 'keep me'


def test_bad_storage_and_parents(tmp_path):
    with pytest.raises(StorageError, match="unknown storage 'rosbag1' \\(use sqlite3 or mcap\\)"):
        BagWriter(tmp_path / 'x', TOPICS, 'rosbag1')
    assert list(tmp_path.iterdir()) == []
    (tmp_path / 'file').write_text('')
    with pytest.raises(BagError, match='parent of output bag .* is not a directory'):
        ThreadedBagWriter(tmp_path / 'file' / 'x', TOPICS)
    # a missing parent is created, as rosbag2 does
    ThreadedBagWriter(tmp_path / 'new' / 'deeper' / 'x', TOPICS).close()
    assert sorted(p.name for p in (tmp_path / 'new' / 'deeper' / 'x').iterdir()) == \
        ['metadata.yaml', 'x_0.db3']
