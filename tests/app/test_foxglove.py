"""app/foxglove.py and the recordings of app/visualisation.py.

Every well-known message of a recording validates against Foxglove's published JSON
Schemas (the ``@foxglove/schemas`` npm package, installed by the test), the vendored
copy equals that package, the rotation is that of eq. 2, and every message path of the
shipped layout (docs/foxglove/) resolves in a recording.
"""

from __future__ import annotations

import json
import math
import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader
from numpy.testing import assert_allclose

from walkassist.app import foxglove
from walkassist.app.visualisation import walk_assist_logger

import mcap_npm
from mcap_checks import check_layout_resolves
from mcap_fake_view import FakeView, drive

@pytest.fixture(scope="module")
def npm():
    return mcap_npm.install()


@pytest.fixture(scope="module")
def fake_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fox")
    path = tmp / "run.mcap"
    drive(walk_assist_logger(path), FakeView(tmp / "fmus"), 400)
    return path


def _quat_to_matrix(q):
    x, y, z, w = q["x"], q["y"], q["z"], q["w"]
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@pytest.mark.parametrize("theta, alpha", [(0.0, 0.0), (math.pi / 2, 0.0997),
                                          (math.pi / 2, -0.2), (2.5, 0.3), (-1.0, 0.05)])
def test_rotation_is_eq_2(theta, alpha):
    r = foxglove.rotation_matrix(theta, alpha)
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    # eq. 2, element by element
    assert_allclose(r, [[ct, -st, 0], [ca * st, ca * ct, -sa], [sa * st, sa * ct, ca]],
                    atol=1e-15)
    # the heading x' of eq. 3 is R's first column
    assert_allclose(r[:, 0], [ct, st * ca, st * sa], atol=1e-15)
    q = foxglove.rotation_quaternion(theta, alpha)
    assert_allclose(sum(v * v for v in q.values()), 1.0, atol=1e-15)
    assert_allclose(_quat_to_matrix(q), r, atol=1e-12)


def test_uphill_heading_climbs():
    # walking up the y axis (theta = pi/2) on a rising slope: x' points up
    q = foxglove.rotation_quaternion(math.pi / 2, 0.1)
    heading = _quat_to_matrix(q)[:, 0]
    assert heading[2] > 0 and heading[1] > 0


def test_vendored_schemas_equal_the_npm_package(npm):
    for name, text in foxglove.SCHEMAS.items():
        assert json.loads(text) == mcap_npm.foxglove_schema(name.split(".", 1)[1])


def test_every_well_known_message_validates(npm, fake_run):
    validators = {}
    seen = set()
    with open(fake_run, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if not schema.name.startswith("foxglove."):
                continue
            if schema.name not in validators:
                published = mcap_npm.foxglove_schema(schema.name.split(".", 1)[1])
                assert json.loads(schema.data) == published
                validators[schema.name] = jsonschema.Draft7Validator(published)
            validators[schema.name].validate(json.loads(message.data))
            seen.add(channel.topic)
    assert seen == {"/tf", "/walker/pose", "/controller/plan", "/scene",
                    "/walker/user_force", "/log"}


def test_force_arrow_follows_the_push():
    fwd = foxglove.force_arrow_entity(0, 10.0, scale=0.05)["arrows"][0]
    back = foxglove.force_arrow_entity(0, -4.0, scale=0.05)["arrows"][0]
    assert_allclose(fwd["shaft_length"], 0.5) and assert_allclose(back["shaft_length"], 0.2)
    assert fwd["pose"]["orientation"]["w"] == 1.0 and back["pose"]["orientation"]["z"] == 1.0


def test_terrain_follows_the_slope():
    from walkassist.models.slope import LogisticSlope

    slope = LogisticSlope(h=0.2, k=2.0, y0=3.0)
    tri = foxglove.terrain_entity(0, slope, x_range=(-1, 1), y_range=(0, 6), n=31)
    points = tri["triangles"][0]["points"]
    ys = np.array([p["y"] for p in points])
    assert_allclose([p["z"] for p in points], slope.height(ys), atol=1e-4)  # 0.1 mm
    assert max(tri["triangles"][0]["indices"]) == len(points) - 1


def test_terrain_shows_its_relief():
    """Tinted by height, a mesh on the surface and a border along the profile."""
    from walkassist.models.slope import LogisticSlope

    slope = LogisticSlope(h=0.2, k=2.0, y0=3.0)
    hill = foxglove.terrain_entity(0, slope, x_range=(-1, 1), y_range=(0, 6), n=31)
    surface = hill["triangles"][0]
    assert len(surface["colors"]) == len(surface["points"])
    by_height = sorted(zip((p["z"] for p in surface["points"]), surface["colors"]),
                       key=lambda pair: pair[0])
    assert by_height[0][1] != by_height[-1][1]
    mesh, border = hill["lines"]
    assert mesh["type"] == 2 and border["type"] == 1
    for line in (mesh, border):
        zs = np.array([p["z"] for p in line["points"]])
        ys = np.array([p["y"] for p in line["points"]])
        assert_allclose(zs, slope.height(ys) + 0.005, atol=1e-4)
    # lines up the slope at x = -1, 0, 1 (every metre) through the 31 samples, and 7 across
    assert len(mesh["points"]) == 3 * 31 + 2 * 7
    assert {p["x"] for p in mesh["points"]} == {-1.0, 0.0, 1.0}
    assert max(mesh["indices"]) == len(mesh["points"]) - 1
    flat = foxglove.terrain_entity(0, None, x_range=(-1, 1), y_range=(0, 6), n=31)
    assert len({tuple(c.values()) for c in flat["triangles"][0]["colors"]}) == 1


def test_layout_paths_resolve_in_a_recording(fake_run):
    assert check_layout_resolves(fake_run) >= 20
