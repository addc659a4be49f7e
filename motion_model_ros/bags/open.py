"""Opening a bag for reading: the one opener of every tool (rosbags)."""

import os
from pathlib import Path
from typing import Any, Type, Union

from ..errors import one_line
from .errors import BagError

PathLike = Union[str, 'os.PathLike[str]']


def open_bag(path: PathLike, error: Type[Exception] = BagError) -> Any:
    """
    Open a rosbag2 directory (or a single .db3/.mcap file) for reading with rosbags.

    :return: an open ``rosbags.rosbag2.Reader``: close it when done.
    :raises error: the path does not exist, is not a bag, or the bag is corrupt.
    """
    from rosbags.rosbag2 import Reader
    bag = Path(path)
    if not bag.exists():
        raise error(f'bag {str(bag)!r} does not exist')
    if bag.is_dir() and not (bag / 'metadata.yaml').exists():
        raise error(f'{str(bag)!r} is not a rosbag2 directory (no metadata.yaml)')
    try:
        reader = Reader(bag)
        reader.open()
    except Exception as exc:  # noqa: B902 - rosbags, apsw, mcap and OS errors alike
        raise error(f'cannot read bag {str(bag)!r}: {one_line(exc)}') from None
    return reader
