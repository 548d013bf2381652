"""The on-disk cache of fitted references: keys, hits, corrupt entries, locations."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal

import spil
from spil.imitation import disk_cache
from spil.imitation.disk_cache import cache_dir, cached_arrays, cached_reference, clear_cache
from spil.imitation.manifolds.sphere import Sphere
from spil.imitation.reference import ReferenceTrajectory


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SPIL_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


class Counter:
    def __init__(self, value=None):
        self.calls = 0
        self.value = {"x": np.arange(5.0)} if value is None else value

    def __call__(self):
        self.calls += 1
        return self.value


def test_second_call_is_a_hit_with_equal_arrays(cache):
    build = Counter({"x": np.linspace(0, 1, 7), "k": np.int64(3)})
    inputs = {"a": np.eye(2), "n": 3, "name": "S"}
    first = cached_arrays("test-entry", inputs, build)
    second = cached_arrays("test-entry", dict(inputs), build)
    assert build.calls == 1
    assert_array_equal(first["x"], second["x"])
    assert int(second["k"]) == 3 and set(second) == {"x", "k"}
    assert len(list(cache.glob("test-entry-*.npz"))) == 1
    assert not list(cache.glob(".*tmp"))  # atomic writes leave no temporaries


@pytest.mark.parametrize(
    "change",
    [
        {"a": np.eye(2) * (1 + 1e-16 + 2**-52)},  # one ulp
        {"a": np.eye(2).astype(np.float32)},  # dtype
        {"a": np.eye(2).reshape(1, 4)},  # shape
        {"n": 4},
        {"n": 3.0},  # type
        {"name": "s"},
        {"extra": None},
    ],
)
def test_any_change_of_inputs_is_a_new_entry(cache, change):
    build = Counter()
    inputs = {"a": np.eye(2), "n": 3, "name": "S"}
    cached_arrays("test-entry", inputs, build)
    cached_arrays("test-entry", {**inputs, **change}, build)
    assert build.calls == 2


def test_another_release_is_a_new_entry(cache, monkeypatch):
    build = Counter()
    cached_arrays("test-entry", {"n": 1}, build)
    monkeypatch.setattr(spil, "__version__", spil.__version__ + ".post1")
    cached_arrays("test-entry", {"n": 1}, build)
    assert build.calls == 2


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "foreign", "old_format"])
def test_corrupt_or_foreign_entries_are_ignored_and_rebuilt(cache, damage):
    build = Counter()
    cached_arrays("test-entry", {"n": 1}, build)
    (path,) = cache.glob("test-entry-*.npz")
    raw = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(b"not a zip file" * 10)
    elif damage == "truncated":
        path.write_bytes(raw[: len(raw) // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "foreign":  # a valid npz of another key at this path
        np.savez(path, x=np.zeros(2), __format__=np.int64(1), __key__=np.str_("0" * 64))
    else:
        np.savez(path, x=np.zeros(2), __format__=np.int64(0), __key__=np.str_("0" * 64))
    again = cached_arrays("test-entry", {"n": 1}, build)
    assert build.calls == 2
    assert_array_equal(again["x"], np.arange(5.0))
    # the rebuilt entry replaced the damaged one
    cached_arrays("test-entry", {"n": 1}, build)
    assert build.calls == 2


def test_disabled_or_unwritable_cache_still_returns_the_arrays(tmp_path, monkeypatch):
    build = Counter()
    monkeypatch.setenv("SPIL_CACHE_DIR", "off")
    assert cache_dir() is None
    for _ in range(2):
        assert_array_equal(cached_arrays("test-entry", {"n": 1}, build)["x"], np.arange(5.0))
    assert build.calls == 2
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    monkeypatch.setenv("SPIL_CACHE_DIR", str(blocker / "cache"))  # cannot be created
    assert_array_equal(cached_arrays("test-entry", {"n": 1}, build)["x"], np.arange(5.0))


def test_cache_directory_resolution(tmp_path, monkeypatch):
    monkeypatch.setenv("SPIL_CACHE_DIR", str(tmp_path / "explicit"))
    assert cache_dir() == tmp_path / "explicit"
    monkeypatch.delenv("SPIL_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "spil"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "spil"

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.setattr(disk_cache.Path, "home", staticmethod(no_home))
    assert cache_dir() is None
    build = Counter()
    cached_arrays("test-entry", {"n": 1}, build)
    cached_arrays("test-entry", {"n": 1}, build)
    assert build.calls == 2


def test_clear_cache(cache):
    cached_arrays("test-a", {"n": 1}, Counter())
    cached_arrays("test-b", {"n": 1}, Counter())
    assert clear_cache("test-a") == 1
    assert [p.name.split("-")[1] for p in cache.glob("*.npz")] == ["b"]
    assert clear_cache() == 1 and not list(cache.glob("*.npz"))


@pytest.mark.parametrize(
    "name, inputs, build, error, match",
    [
        ("bad name/..", {}, Counter(), ValueError, "name"),
        ("", {}, Counter(), ValueError, "name"),
        ("ok", {"a": [1, 2]}, Counter(), TypeError, "cache input 'a'"),
        ("ok", {"a": np.array([object()])}, Counter(), TypeError, "cache input 'a'"),
        ("ok", {}, Counter({"__key__": np.zeros(1)}), ValueError, "array names"),
    ],
)
def test_bad_arguments_are_named(cache, name, inputs, build, error, match):
    with pytest.raises(error, match=match):
        cached_arrays(name, inputs, build)


def test_cached_references_are_bit_identical_on_miss_and_hit(cache):
    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 20)
    a = rng.normal(size=(20, 2, 2))
    ref = ReferenceTrajectory(t, rng.normal(size=(20, 2)), a @ np.swapaxes(a, 1, 2) + np.eye(2))
    miss = cached_reference("test-ref", {"seed": 0}, lambda: ref)
    hit = cached_reference("test-ref", {"seed": 0}, lambda: pytest.fail("rebuilt"))
    for field in ("inputs", "means", "covariances"):
        assert_array_equal(getattr(miss, field), getattr(hit, field))
        assert_array_equal(getattr(miss, field), getattr(ref, field))
    assert miss.duration is None and hit.duration is None


def test_manifold_references_are_keyed_by_the_manifold(cache):
    from spil.imitation.manifolds.reference import ManifoldReference

    def reference(sphere):
        rng = np.random.default_rng(1)
        mu = sphere.random_points(rng, 10)
        cov = sphere.covariance_from_intrinsic(mu, np.broadcast_to(np.eye(2) * 0.1, (10, 2, 2)))
        return ManifoldReference(sphere, np.linspace(0, 1, 10), mu, cov, duration=2.0)

    calls = []
    for radius in (1.0, 2.0, 1.0):
        s = Sphere(2, radius=radius)
        out = cached_reference(
            "test-mref", {}, lambda s=s: calls.append(1) or reference(s), manifold=s
        )
        assert out.manifold == s and out.duration == 2.0
        assert np.max(s.on_manifold_error(out.means)) < 1e-12
    assert len(calls) == 2
    assert disk_cache.FORMAT_VERSION == 1
