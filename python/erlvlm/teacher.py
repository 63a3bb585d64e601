"""Teachers from numpy: rate frames with the synthetic teacher (ground truth plus noise) or a
VLM (Gemini, any OpenAI-compatible server), through the answer store `erlvlm rate` uses."""

import numpy as np

from . import _erlvlm
from ._settings import overrides

# Keys a teacher reads that are not teacher.* ones.
_SHARED_KEYS = {"num_ratings", "rating_labels", "task_description"}


class Answer:
    """One segment's answer: a rating (0 = worst) and its label, or a failure (its name, e.g.
    "timeout", as the answer store's failures.jsonl names them, and a one-line error); never both. ``cached``: served from the answer store."""

    __slots__ = ("rating", "label", "failure", "error", "analysis", "cached", "ok")

    def __init__(self, rating, label, failure, error, analysis, cached, ok):
        self.rating, self.label, self.failure, self.error = rating, label, failure, error
        self.analysis, self.cached, self.ok = analysis, cached, ok

    def __repr__(self):
        if self.ok:
            return f"Answer(rating={self.rating}, label={self.label!r}, cached={self.cached})"
        return f"Answer(failure={self.failure!r}, error={self.error!r})"


def _teacher_key(key):
    key = key.replace("__", ".")
    return key if key in _SHARED_KEYS or key.startswith("teacher.") else "teacher." + key


class Teacher:
    """``Teacher("openai", base_url="http://localhost:8000/v1", model="...")``,
    ``Teacher("gemini")`` (GEMINI_API_KEY from the environment) or ``Teacher("synthetic")``.
    Settings are the teacher.* keys without their prefix (model, base_url, concurrency,
    cache_dir, budget, ...) and num_ratings, rating_labels; a VLM's answers are stored in
    $XDG_CACHE_HOME/erlvlm/answers unless cache_dir says otherwise ("" for none)."""

    def __init__(self, kind="synthetic", *, task="", **settings):
        # One C++ teacher per task description (make_teacher reads it from the settings); the
        # budget (budget=N) counts per task.
        self.kind = kind
        self._settings = {_teacher_key(k): v for k, v in settings.items()}
        self._settings["teacher.kind"] = kind
        self._by_task = {}
        self._default_task = task
        self._core(task)  # every setting is checked now, before any image is rated

    def _core(self, task):
        if task not in self._by_task:
            self._by_task[task] = _erlvlm.Teacher(overrides(dict(self._settings, task_description=task)))
        return self._by_task[task]

    @property
    def name(self):
        return self._core(self._default_task).name

    @property
    def labels(self):
        return list(self._core(self._default_task).labels)

    def stats(self):
        """Queries, cache hits, requests, retries, budget used and failures by name, summed
        over every task this teacher rated for."""
        total = {"queries": 0, "cache_hits": 0, "requests": 0, "retries": 0, "budget_used": 0, "failures": {}}
        for core in self._by_task.values():
            for key, value in core.stats.items():
                if key == "failures":
                    for name, count in value.items():
                        total["failures"][name] = total["failures"].get(name, 0) + count
                else:
                    total[key] += value
        return total

    def rate(self, images, task=None, *, progress=None, success=None):
        """Answers for uint8 images [N, H, W, 3] (one frame a segment) or [N, T, H, W, 3], rated
        against ``task`` (e.g. "open the drawer"). The synthetic teacher rates from
        ``progress`` (and ``success``), one value per frame."""
        images = np.asarray(images)
        if images.dtype != np.uint8:
            raise ValueError(f"rate(images): expected uint8 images [N, H, W, 3], got {images.dtype}")
        core = self._core(self._default_task if task is None else task)
        progress = None if progress is None else np.asarray(progress, dtype=np.float64)
        success = None if success is None else np.asarray(success, dtype=bool)
        return [Answer(**a) for a in core.rate(images, progress, success)]

    def __repr__(self):
        return f"Teacher({self.name!r})"
