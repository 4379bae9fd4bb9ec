"""The detections asset on a real archive, a real ONNX model (constant outputs, so the expected
rows are known), a real Dagster instance and the warehouse."""

import dagster as dg
import numpy as np
import pytest

from dalek_assets.defs.detection_assets import DetectorResource, detections
from dalek_assets.defs.ingest_assets import video_segments
from dalek_assets.defs.resources import ArchiveResource, SiteResource, WarehouseResource
from dalek_assets.defs.tracking_assets import TrackerResource, tracks, trajectories
from dalek_assets.warehouse.store import Warehouse
from tests.conftest import DAY
from tests.test_detector_onnx import constant_model

# cx, cy, w, h, obj, cls0, cls1 in the native 512x640 input: one box in the sky, one reaching
# into camera 1's treeline at the bottom of the image.
ROWS = np.array([[200.0, 100.0, 6.0, 4.0, 0.9, 0.9, 0.1],
                 [320.0, 505.0, 8.0, 8.0, 0.9, 0.1, 0.8]], np.float32)


def test_detections_of_a_camera_day(faulty_archive, tmp_path):
    model = tmp_path / "model.onnx"
    model.write_bytes(constant_model(ROWS, input_shape=("batch", 3, 512, 640),
                                     metadata={"stride": "8",
                                               "names": "{0: 'airplane', 1: 'bird'}"}))
    resources = {"site": SiteResource(), "archive": ArchiveResource(root=str(faulty_archive)),
                 "warehouse": WarehouseResource(root=str(tmp_path / "wh")),
                 "detector": DetectorResource(model_path=str(model)),
                 "tracker": TrackerResource()}
    with dg.instance_for_test(temp_dir=str(tmp_path)) as instance:
        result = dg.materialize([video_segments, detections, tracks, trajectories],
                                partition_key=f"1|{DAY}",
                                instance=instance, resources=resources)
        assert result.success
        mat = instance.get_latest_materialization_event(
            dg.AssetKey("detections")).asset_materialization
        assert mat.metadata["dagster/row_count"].value == 3 * 20 * 2
        assert "data:image/png;base64," in mat.metadata["plots"].value
        assert mat.metadata["frames_read"].value == 60
    wh = Warehouse(tmp_path / "wh")
    _, rows = wh.query("select class_name, masked, count(*), min(score), count(distinct "
                       "detection_id) from detections group by 1, 2 order by 1")
    assert [r[:3] + r[4:] for r in rows] == [("airplane", False, 60, 60), ("bird", True, 60, 60)]
    assert [r[3] for r in rows] == pytest.approx([0.9 * 0.9, 0.9 * 0.8], abs=1e-6)
    _, seg = wh.query("select count(*), sum(frames_read), sum(decode_errors) "
                      "from detection_segments")
    assert seg == [(3, 60, 0)]  # only the 3 ok segments are read; bad files are not touched
    _, ts = wh.query("select min(timestamp), max(timestamp) from detections")
    assert (ts[0][1] - ts[0][0]).total_seconds() > 600  # 3 segments 5 min apart

    # Tracks: both boxes are tracked in each segment, the treeline one too (the paper masks
    # after tracking); the segments are 5 minutes apart (more than max_age frames), so each one
    # starts new tracks. Every track point carries its detection's mask flag.
    _, trk = wh.query("select count(distinct track_id), count(*), count(distinct detection_id), "
                      "count(*) filter (where masked) from tracks")
    assert trk == [(6, 120, 120, 60)]
    _, joined = wh.query("select count(*) from tracks t join detections d using (detection_id) "
                         "where t.masked <> d.masked or d.masked <> (d.class_name = 'bird')")
    assert joined == [(0,)]
    _, traj = wh.query("select points, sky_points, path_length_px, duration_s, mean_area_px2, "
                       "sky_path_length_px from trajectories order by sky_points desc, track_id")
    assert [r[:2] for r in traj] == [(20, 20)] * 3 + [(20, 0)] * 3
    assert all(r[2] == pytest.approx(0.0, abs=1e-3) and r[3] == pytest.approx(1.9) for r in traj)
    assert traj[0][4] == pytest.approx(24.0, rel=1e-3)
    assert traj[0][5] == pytest.approx(0.0, abs=1e-3) and traj[-1][5] is None  # no sky point
