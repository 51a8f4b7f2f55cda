"""The on-disk cache of the robot's link geometry (`wgp.collision.geometry_cache_dir`): it returns what a fresh fit of
the meshes gives, a new process reads it instead of fitting, and a file it cannot read is fitted again."""

import io
import os
import stat

import numpy as np
import pytest

import wgp.collision as collision
from wgp.robot import load_robot


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("WGP_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture(scope="module")
def fresh():
    """The spheres and convex parts fitted from the meshes, without any cache: {link: (centers, radii)}, [(link, vertices)]."""
    robot = load_robot()
    spheres = {}
    for link, mesh in robot.collision_meshes.items():
        s = collision.fit_link_spheres(mesh)
        spheres[link] = (s.centers, s.radii)
    parts = [(link, np.asarray(h.vertices)) for link, m in robot.collision_meshes.items() for h in collision._convex_parts(m)]
    return spheres, parts


def _geometry(robot):
    """What the CollisionChecker is built from: robot_spheres and robot_hulls, in the form of `fresh`."""
    spheres = {link: (s.centers, s.radii) for link, s in collision.robot_spheres(robot).items()}
    chain = robot.chain()
    hulls = collision.robot_hulls(robot, chain)
    parts = [(chain.link_names[i], v) for i, v in zip(hulls.part_link, hulls.part_vertices)]
    return spheres, parts


def _assert_same(got, want):
    (s1, p1), (s2, p2) = got, want
    assert list(s1) == list(s2)
    for link in s1:
        for a, b in zip(s1[link], s2[link]):
            np.testing.assert_array_equal(a, b, err_msg=link)
    by_link = [{}, {}]
    for parts, found in zip((p1, p2), by_link):
        for link, v in parts:
            found.setdefault(link, []).append(v)
    assert by_link[0].keys() == by_link[1].keys()
    for link, vs in by_link[0].items():
        assert len(vs) == len(by_link[1][link]), link
        for a, b in zip(vs, by_link[1][link]):
            np.testing.assert_array_equal(a, b, err_msg=link)


def _forbid_fitting(monkeypatch):
    def no_fit(*args, **kwargs):
        raise AssertionError("fitted the meshes although the cache holds their geometry")

    monkeypatch.setattr(collision, "fit_link_spheres", no_fit)
    monkeypatch.setattr(collision, "_convex_parts", no_fit)


def test_a_new_robot_reads_the_cached_geometry_and_it_equals_a_fresh_fit(cache, fresh, monkeypatch):
    umask = os.umask(0o022)
    try:
        _assert_same(_geometry(load_robot()), fresh)  # a new Robot object: the in-process caches miss; fitted and stored
    finally:
        os.umask(umask)
    assert sorted(p.name.split("-")[0] for p in cache.iterdir()) == ["hulls", "spheres"]  # no temporary file left
    assert {stat.S_IMODE(p.stat().st_mode) for p in cache.iterdir()} == {0o644}  # the umask's: other users may read them
    _forbid_fitting(monkeypatch)
    _assert_same(_geometry(load_robot()), fresh)  # another process would see only the files
    with pytest.raises(AssertionError, match="fitted the meshes"):  # another margin is another file
        collision.robot_spheres(load_robot(), margin=0.03)


def _clear_process_caches():
    """What a new process starts with: no geometry in memory (the robot keeps its loaded meshes)."""
    collision._robot_spheres_cached.cache_clear()
    collision._convex_part_vertices.cache_clear()


def _npz(**arrays) -> bytes:
    out = io.BytesIO()
    np.savez(out, **arrays)
    return out.getvalue()


def test_a_corrupt_cache_file_is_fitted_again_and_an_unwritable_folder_is_skipped(cache, fresh, monkeypatch, tmp_path):
    robot = load_robot()
    _geometry(robot)
    files = sorted(cache.iterdir())
    with np.load(files[1]) as f:  # spheres-...
        good = {k: f[k] for k in f.files}
    npy = io.BytesIO()
    np.save(npy, np.zeros(3))
    files[0].write_bytes(files[0].read_bytes()[:100])  # hulls-...: truncated
    for spoilt in (files[1].read_bytes()[:100], npy.getvalue(),  # truncated; an .npy, not an archive
                   _npz(**{**good, "counts": good["counts"] + 1})):  # loads, but the rows do not add up
        files[1].write_bytes(spoilt)
        _clear_process_caches()
        _assert_same(_geometry(robot), fresh)
    with monkeypatch.context() as m:
        _forbid_fitting(m)
        _assert_same(_geometry(load_robot()), fresh)  # and written again, whole
    assert sorted(cache.iterdir()) == files
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("WGP_CACHE_DIR", str(blocker / "cache"))
    _clear_process_caches()
    _assert_same(_geometry(robot), fresh)


def test_the_key_follows_the_meshes_their_placement_and_the_libraries(cache, monkeypatch):
    _geometry(load_robot())
    _forbid_fitting(monkeypatch)
    _geometry(load_robot())  # the same geometry: read

    def changed(edit):
        robot = load_robot()
        link, elems = next((link, e) for link, e in robot._collision_elems.items() if e)
        edit(robot, link, elems)
        with pytest.raises(AssertionError, match="fitted the meshes"):
            collision.robot_spheres(robot)

    def other_mesh_file(robot, link, elems):  # another link's mesh file: other bytes
        other = next(e for name, e in robot._collision_elems.items() if e and name != link)[0][1].find("mesh").get("filename")
        elems[0][1].find("mesh").set("filename", other)

    changed(other_mesh_file)
    changed(lambda robot, link, elems: elems[0][1].find("mesh").set("scale", "1.01 1 1"))
    changed(lambda robot, link, elems: elems.__setitem__(0, (elems[0][0] + np.array([0.001, 0, 0, 0, 0, 0, 0]), elems[0][1])))
    real = collision.metadata.version
    monkeypatch.setattr(collision.metadata, "version", lambda name: "0.0" if name == "trimesh" else real(name))
    with pytest.raises(AssertionError, match="fitted the meshes"):
        collision.robot_spheres(load_robot())


def test_a_robot_without_collision_meshes_has_no_spheres_nor_parts(cache, tmp_path):
    urdf = tmp_path / "pendulum.urdf"
    urdf.write_text("""<robot name="pendulum"><link name="base"/><link name="arm"/>
        <joint name="hinge" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 1 0"/>
        <limit lower="-1" upper="1" velocity="2"/></joint></robot>""")
    for _ in range(2):  # fitted, then read
        robot = load_robot(urdf, tool_link="arm", tcp_offset=(0, 0, 0))
        assert collision.robot_spheres(robot) == {}
        assert collision.robot_hulls(robot, robot.chain()).part_count == 0
