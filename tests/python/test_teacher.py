"""erlvlm.Teacher: the synthetic teacher from ground truth, and the openai teacher against the
C++ teacher tests' stand-in server (answer store included), and bad settings."""
import os

import numpy as np
import pytest

import erlvlm

TASK = "open the drawer"


def frames(n, size=32, seed=0):
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


def test_synthetic_teacher_rates_from_progress_and_fails_without_it():
    teacher = erlvlm.Teacher("synthetic", thresholds=[0.2, 0.6])
    answers = teacher.rate(frames(3), TASK, progress=[0.1, 0.5, 0.9], success=[False, False, True])
    assert [a.rating for a in answers] == [0, 1, 2]
    assert [a.label for a in answers] == ["Bad", "Average", "Good"] and all(a.ok for a in answers)
    failed = teacher.rate(frames(1), TASK)[0]
    assert not failed.ok and failed.rating is None and failed.label is None
    assert failed.failure == "no_ground_truth" and failed.error
    segments = teacher.rate(frames(4).reshape(2, 2, 32, 32, 3), TASK, progress=[[0, 0.1], [0.5, 0.95]],
                            success=[[False, False], [False, True]])
    assert [a.rating for a in segments] == [0, 2]  # a segment's rating is its last frame's; Good means success


@pytest.fixture
def server():
    _fake_vlm = pytest.importorskip("_fake_vlm")
    os.environ["ERLVLM_PY_TEST_KEY"] = "test-key-0123456789"
    return _fake_vlm.FakeVlm(analysis="The drawer is open.", rating='{"rating": "Average"}')


def openai(server, tmp_path, **kw):
    return erlvlm.Teacher("openai", base_url=server.url + "/v1", model="test-vlm", api_key_env="ERLVLM_PY_TEST_KEY",
                          cache_dir=str(tmp_path / "answers"), timeout_s=5, backoff_base_s=0.01, **kw)


def test_openai_teacher_against_the_local_server_and_its_answer_store(server, tmp_path):
    teacher = openai(server, tmp_path)
    assert teacher.name == "openai:test-vlm"
    answers = teacher.rate(frames(2), TASK)
    assert [(a.rating, a.label, a.ok, a.cached) for a in answers] == [(1, "Average", True, False)] * 2
    assert answers[0].analysis == "The drawer is open."
    asked = server.count
    assert asked == 4  # two stages a frame
    again = openai(server, tmp_path).rate(frames(2), TASK)  # a new teacher, the same store
    assert all(a.cached and a.rating == 1 for a in again) and server.count == asked
    assert teacher.stats()["queries"] == 2


def test_an_unreachable_server_is_a_failed_answer_not_an_exception(tmp_path):
    teacher = erlvlm.Teacher("openai", base_url="http://127.0.0.1:9/v1", model="m", api_key_env="ERLVLM_NO_KEY_HERE",
                             cache_dir="", max_retries=0, connect_timeout_s=0.5)
    answer = teacher.rate(frames(1), TASK)[0]
    assert not answer.ok and answer.failure == "transport" and answer.rating is None


@pytest.mark.parametrize("kwargs, message", [
    (dict(kind="openai"), "teacher.model"),
    (dict(kind="claude"), "teacher.kind"),
    (dict(kind="synthetic", accuracy="high"), "teacher.accuracy"),
    (dict(kind="synthetic", no_such_key=1), "no_such_key"),
])
def test_bad_settings_are_value_errors_naming_the_key(kwargs, message):
    with pytest.raises(ValueError, match=message):
        erlvlm.Teacher(**kwargs)


def test_rate_checks_its_arrays():
    teacher = erlvlm.Teacher("synthetic")
    with pytest.raises(ValueError, match="uint8"):
        teacher.rate(frames(2).astype(np.float32), TASK)
    with pytest.raises(ValueError, match="progress"):
        teacher.rate(frames(2), TASK, progress=[0.5])
