"""ROS bags in: the static postures of a recording as a measurement file of any kind (``calib import rosbag``).

* :mod:`.bag`: the topics read into arrays (on ``rosbags``; sqlite3, mcap and ROS 1 bags);
* :mod:`.still`: the still windows of one stream;
* :mod:`.clock`: the clock offset between two streams, from their still windows;
* :mod:`.postures`: the windows paired into postures, the dropped ones with their reasons;
* :mod:`.importer`: the spec, the rows written, checked by the setup kind's reader;
* :mod:`.report`: the report; :mod:`.images`: camera messages; :mod:`.simulate`: synthetic bags.

Nothing here imports ``rosbags`` until a bag is read or written.
"""

from calib.measurements.rosbag.bag import BagError, Request
from calib.measurements.rosbag.importer import BagImport, ImportSpec, import_bag
from calib.measurements.rosbag.still import StillOptions

__all__ = ["BagError", "BagImport", "ImportSpec", "Request", "StillOptions", "import_bag"]
