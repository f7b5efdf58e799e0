"""hipbi-bag reads temperature messages robustly (bags may hold other senders' messages)."""

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from hipbi_ros import bag
from hipbi_ros.nodes import topics


def _temps(ts, names, beta, alpha, sec):
    JointState = ts.types["sensor_msgs/msg/JointState"]
    Header = ts.types["std_msgs/msg/Header"]
    Time = ts.types["builtin_interfaces/msg/Time"]
    return JointState(
        header=Header(stamp=Time(sec=sec, nanosec=0), frame_id=""),
        name=names,
        position=np.asarray(beta, float),
        velocity=np.asarray(alpha, float),
        effort=np.zeros(0),
    )


def test_foreign_and_ragged_temperature_messages_are_counted_not_crashing(tmp_path):
    ts = get_typestore(Stores.ROS2_JAZZY)
    path = tmp_path / "bag"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection(topics.TEMPERATURES, "sensor_msgs/msg/JointState", typestore=ts)
        msgs = [
            _temps(ts, ["goal", "boxes"], [0.6, 0.4], [3.0, 2.0], 1),
            _temps(ts, ["goal", "boxes", "curl"], [0.5, 0.3, 0.2], [1, 1, 1], 2),  # foreign
            _temps(ts, ["goal", "boxes"], [0.7, 0.3], [], 3),  # no alpha
            _temps(ts, ["goal", "boxes"], [0.7], [1.0], 4),  # ragged
        ]
        for k, m in enumerate(msgs):
            w.write(c, (k + 1) * 10**9, ts.serialize_cdr(m, "sensor_msgs/msg/JointState"))
    data = bag.read_bag(str(path))
    t, names, beta, alpha = data.temperatures
    assert names == ["goal", "boxes"]
    assert beta.shape == (2, 2) and np.allclose(beta[:, 0], [0.6, 0.7])
    assert np.isnan(alpha[1]).all()
    assert data.skipped[topics.TEMPERATURES] == 2
