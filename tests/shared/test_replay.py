"""Replaying a BOP sequence as a camera: the schedule's due times, stamps and late frames; the sequence read from
a real rendered dataset (scenes, labels, bad folders); and the frames as they arrive over a real zenoh session."""

from __future__ import annotations

import json
import shutil
import threading

import numpy as np
import pytest
import zenoh

from fsnet.shared.bop import layout
from fsnet.shared.bop.reader import BopReader, ObjectMapping
from fsnet.shared.messages import Frame, decode_frame
from fsnet.shared.replay import ReplaySequence, Schedule, replay_frames
from fsnet.shared.transport import DecodingSubscriber
from tests.datasets import write_tiny_dataset
from tests.shared.test_inference_support import wait_for

SCENES, VIEWS = 2, 3


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_tiny_dataset(tmp_path_factory.mktemp("replay") / "tiny", "test", SCENES, VIEWS, seed=5)


@pytest.fixture(scope="module")
def stored(dataset) -> list[Frame]:
    """The dataset's frames as the BOP reader gives them, in (scene, image) order."""
    return list(BopReader(dataset, "test"))


def same_pixels(a: Frame, b: Frame) -> bool:
    return (np.array_equal(a.depth, b.depth) and a.depth.dtype == b.depth.dtype and np.array_equal(a.rgb, b.rgb)
            and a.meta.intrinsics == b.meta.intrinsics and a.meta.depth_scale_m == b.meta.depth_scale_m)


# --- the schedule --------------------------------------------------------------------------------------------


def test_due_times_and_stamps_are_computed_from_the_start_so_they_never_drift():
    schedule = Schedule(fps=30.0, start_s=1000.0, start_ns=1_700_000_000_000_000_000)
    accumulated = 1000.0
    for _ in range(1_000_000):
        accumulated += 1 / 30.0
    assert schedule.due_s(1_000_000) == 1000.0 + 1_000_000 / 30.0
    assert abs(accumulated - schedule.due_s(1_000_000)) > 1e-7  # what sleeping 1 / fps per frame would drift by
    assert schedule.stamp_ns(30) - schedule.stamp_ns(0) == 1_000_000_000
    assert schedule.stamp_ns(3_000_000) - schedule.start_ns == 100_000 * 1_000_000_000
    steps = {schedule.stamp_ns(k + 1) - schedule.stamp_ns(k) for k in range(1000)}
    assert steps == {33_333_333, 33_333_334}


def test_a_frame_is_late_once_its_slot_has_passed_and_the_current_one_is_next():
    schedule = Schedule(fps=10.0, start_s=0.0, start_ns=0)
    assert schedule.first_on_time(0, 0.05) == 0  # inside frame 0's slot [0, 0.1)
    assert schedule.first_on_time(0, 0.1) == 1 and schedule.is_late(0, 0.1)
    assert schedule.first_on_time(0, 0.35) == 3  # frames 0, 1 and 2 are late
    assert schedule.first_on_time(5, 0.35) == 5 and not schedule.is_late(5, 0.35)  # early: wait for its due time
    odd = Schedule(fps=29.97, start_s=12345.678, start_ns=0)
    for k in range(2000):  # at the exact start of each slot, floor() of a rounded product must not be one off
        assert odd.first_on_time(0, odd.due_s(k)) == k


def test_unpaced_every_frame_is_due_at_once_and_none_is_late():
    schedule = Schedule(fps=0.0, start_s=5.0, start_ns=0)
    assert schedule.due_s(10_000) == 5.0 and schedule.first_on_time(3, 1e9) == 3
    with pytest.raises(ValueError, match="fps"):
        Schedule(fps=-1.0, start_s=0.0, start_ns=0)


# --- the sequence --------------------------------------------------------------------------------------------


def test_the_sequence_is_the_datasets_frames_in_scene_and_image_order(dataset, stored):
    sequence = ReplaySequence(dataset)
    assert len(sequence) == SCENES * VIEWS
    for i, want in enumerate(stored):
        got = sequence[i]
        assert same_pixels(got, want) and np.array_equal(got.mask, want.mask)
        assert got.meta.objects == want.meta.objects and got.meta.objects


def test_scenes_are_picked_in_the_order_given_from_a_dataset_or_a_split_folder(dataset, stored):
    for folder in (dataset, dataset / "test"):
        sequence = ReplaySequence(folder, scenes=[1, 0, 1])
        assert len(sequence) == SCENES * VIEWS
        order = [*range(VIEWS, 2 * VIEWS), *range(VIEWS)]
        assert all(same_pixels(sequence[i], stored[j]) for i, j in enumerate(order))
    assert sequence.describe(VIEWS) == f"image 0 of scene {dataset / 'test' / '000000'}"


def test_without_labels_a_frame_is_a_cameras_no_objects_and_an_empty_mask(dataset, stored):
    sequence = ReplaySequence(dataset, labels=False)
    for i, want in enumerate(stored):
        got = sequence[i]
        assert same_pixels(got, want)
        assert got.meta.objects == [] and not got.mask.any() and want.mask.any()


def broken_copy(dataset, tmp_path, name):
    copy = tmp_path / name
    shutil.copytree(dataset, copy)
    return copy


def test_bad_folders_are_refused_naming_the_folder(dataset, tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path / "missing")):
        ReplaySequence(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match=f"{tmp_path / 'empty'} holds no BOP split folder"):
        ReplaySequence(tmp_path / "empty")
    bad_json = broken_copy(dataset, tmp_path, "bad-json")
    (bad_json / "test" / "000001" / layout.SCENE_GT_JSON).write_text("{not json")
    with pytest.raises(ValueError, match=f"{bad_json / 'test' / '000001' / layout.SCENE_GT_JSON} is not valid JSON"):
        ReplaySequence(bad_json)
    no_depth = broken_copy(dataset, tmp_path, "no-depth")
    depth = layout.depth_path(no_depth / "test" / "000000", 0)
    depth.unlink()
    with pytest.raises(ValueError, match=f"{no_depth}: the first frame cannot be read: .*missing BOP image {depth}"):
        ReplaySequence(no_depth)
    public = broken_copy(dataset, tmp_path, "public")
    for sidecar in (public / "test").glob(f"*/{layout.SCENE_FSNET_JSON}"):
        sidecar.unlink()
    with pytest.raises(ValueError, match="no fsnet sidecar .* category map"):
        ReplaySequence(public)
    assert len(ReplaySequence(public, labels=False, category_map={1: ObjectMapping("can")})) == SCENES * VIEWS


def test_scenes_must_exist_and_belong_to_one_split(dataset, tmp_path):
    with pytest.raises(ValueError, match=r"has no scene 7 \(it holds scenes 0, 1\)"):
        ReplaySequence(dataset, scenes=[0, 7])
    two_splits = broken_copy(dataset, tmp_path, "two-splits")
    shutil.copytree(two_splits / "test", two_splits / "val")
    assert len(ReplaySequence(two_splits)) == 2 * SCENES * VIEWS
    with pytest.raises(ValueError, match=f"holds the splits test, val.*{two_splits / 'test'}"):
        ReplaySequence(two_splits, scenes=[0])


def test_an_unreadable_frame_names_its_file(dataset, tmp_path):
    from fsnet.shared.replay import FrameReadError

    copy = broken_copy(dataset, tmp_path, "one-bad")
    rgb = layout.rgb_path(copy / "test" / "000001", 1)
    rgb.write_bytes(b"not a png")
    sequence = ReplaySequence(copy)
    with pytest.raises(FrameReadError, match=f"image 1 of scene .*000001: cannot read image {rgb}"):
        sequence[VIEWS + 1]
    camera = copy / "test" / "000001" / layout.SCENE_CAMERA_JSON
    entries = json.loads(camera.read_text())
    del entries["2"]
    camera.write_text(json.dumps(entries))
    with pytest.raises(FrameReadError, match="image 2 of scene .*000001: its scene's JSON files lack the entry '2'"):
        ReplaySequence(copy)[VIEWS + 2]


# --- the stream ----------------------------------------------------------------------------------------------


class Received:
    def __init__(self) -> None:
        self.frames: list[Frame] = []
        self.lock = threading.Lock()

    def __call__(self, frame: Frame, _sample: zenoh.Sample) -> None:
        with self.lock:
            self.frames.append(frame)


def replay_into(session_pair, sequence, source_id="cam-replay", **options):
    publisher, subscriber = session_pair
    got = Received()
    with DecodingSubscriber(subscriber, f"fsnet/frames/{source_id}", decode_frame, got):
        report = replay_frames(sequence, publisher, source_id=source_id, **options)
        wait_for(lambda: len(got.frames) == report.sent, what="every frame sent")
    return report, got.frames


def test_replayed_frames_arrive_in_order_with_their_content_once_subscribed(dataset, stored, session_pair):
    report, frames = replay_into(session_pair, ReplaySequence(dataset), fps=0.0)
    assert report.sent == len(stored) and report.skipped == 0 and report.frames_per_s > 0
    assert [f.meta.seq for f in frames] == list(range(len(stored)))  # the wait lost none of the first frames
    for got, want in zip(frames, stored, strict=True):
        assert same_pixels(got, want) and np.array_equal(got.mask, want.mask)
        assert got.meta.objects == want.meta.objects and got.meta.source_id == "cam-replay"
    stamps = [f.meta.stamp_ns for f in frames]
    assert stamps == sorted(stamps) and stamps[0] > 1_600_000_000 * 10 ** 9  # capture times on the wall clock


def test_paced_frames_carry_the_stamps_of_their_slots(dataset, session_pair):
    fps = 20.0
    report, frames = replay_into(session_pair, ReplaySequence(dataset, labels=False), fps=fps, loop=True, max_frames=10)
    assert report.sent + report.skips.get("LATE", 0) == 10 and report.skips.keys() <= {"LATE"}
    first = frames[0].meta
    for frame in frames:  # frame k is stamped start + k / fps, whenever it went out; a late one leaves a gap
        assert frame.meta.stamp_ns - first.stamp_ns == round(frame.meta.seq * 1e9 / fps) - round(first.seq * 1e9 / fps)
        assert frame.meta.objects == [] and not frame.mask.any()


def test_a_loop_starts_again_and_max_frames_ends_it(dataset, stored, session_pair):
    report, frames = replay_into(session_pair, ReplaySequence(dataset, scenes=[1]), fps=0.0, loop=True, max_frames=7)
    assert [f.meta.seq for f in frames] == list(range(7)) and report.sent == 7
    scene_1 = stored[VIEWS:]
    assert all(same_pixels(f, scene_1[f.meta.seq % VIEWS]) for f in frames)
    report, frames = replay_into(session_pair, ReplaySequence(dataset), fps=0.0, max_frames=2)
    assert [f.meta.seq for f in frames] == [0, 1]


def test_unreadable_frames_are_skipped_counted_and_named(dataset, tmp_path, session_pair):
    copy = broken_copy(dataset, tmp_path, "one-missing")
    missing = layout.depth_path(copy / "test" / "000001", 1)
    missing.unlink()
    report, frames = replay_into(session_pair, ReplaySequence(copy), fps=0.0)
    assert report.sent == SCENES * VIEWS - 1 and report.skips == {"UNREADABLE": 1}
    assert str(missing) in report.examples["UNREADABLE"]
    assert VIEWS + 1 not in [f.meta.seq for f in frames]
    for path in (copy / "test").glob("*/depth/*.png"):  # now every frame but the first one read at open fails
        if path != layout.depth_path(copy / "test" / "000000", 0):
            path.unlink()
    sequence = ReplaySequence(copy)
    layout.depth_path(copy / "test" / "000000", 0).unlink()
    report, frames = replay_into(session_pair, sequence, fps=0.0, loop=True)
    assert report.sent == 0 and report.aborted is not None and "no frame of" in report.aborted
    assert report.skips == {"UNREADABLE": len(sequence)}


def test_a_stop_before_any_subscriber_ends_the_wait(dataset, session_pair):
    stop = threading.Event()
    stop.set()
    report = replay_frames(ReplaySequence(dataset), session_pair[0], source_id="nobody", fps=30.0, stop=stop)
    assert report.sent == 0 and report.skipped == 0
