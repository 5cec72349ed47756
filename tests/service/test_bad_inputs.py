"""Hostile and broken uploads and requests: each a 4xx problem+json that says what is wrong.

Every case names the status and the ``code`` it must get, and a word the ``detail``
must contain (so the message is *helpful*, not just present). After the whole suite
the service still answers normally: a good upload and a job submission work, and
Redis and the store are ready.
"""

from __future__ import annotations

import io
import json
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from lineup.meshio import Mesh, export_mesh
from tests.service.helpers import A, cancel_queued, obj_bytes, sphere_family, tetra_obj, upload

PROBLEM = "application/problem+json"


@dataclass
class Case:
    name: str
    send: Callable[[TestClient, dict[str, Any]], Any]
    status: int
    code: str | tuple[str, ...]
    word: str  # must appear in the detail (case-insensitive)


def _up(data: bytes, filename: str, **form: str) -> Callable[[TestClient, dict], Any]:
    return lambda c, ctx: upload(c, A, data, filename, **form)


def _json(path: str, body: Any, headers: dict[str, str] | None = None):  # noqa: ANN202
    def send(c: TestClient, ctx: dict[str, Any]) -> Any:
        b = body(ctx) if callable(body) else body
        # paths may name the fixture's ids: "/v1/meshes/{b0}/basis"
        return c.post(path.format(**ctx), json=b, headers={**A, **(headers or {})})

    return send


def _json_literals(path: str, body: Callable[[dict[str, Any]], Any]):  # noqa: ANN202
    """``_json`` for bodies with JSON's NaN / Infinity literals (httpx refuses to send
    them; Python's json module, and so FastAPI, reads them as floats)."""
    def send(c: TestClient, ctx: dict[str, Any]) -> Any:
        content = json.dumps(body(ctx), allow_nan=True).encode()
        return c.post(path, content=content,
                      headers={**A, "content-type": "application/json"})

    return send


def _raw(path: str, content: bytes, ctype: str | None, auth: dict[str, str] | None = None):  # noqa: ANN202
    def send(c: TestClient, ctx: dict[str, Any]) -> Any:
        h = dict(A if auth is None else auth)
        if ctype:
            h["content-type"] = ctype
        return c.post(path, content=content, headers=h)

    return send


def _glb_of(mesh: Mesh) -> bytes:
    return export_mesh(mesh, "glb")


_tet = tetra_obj()
_blob = sphere_family(1, seed=21)[0]
_good_glb = _glb_of(_blob)
_rng = np.random.default_rng(0)
_random = _rng.integers(0, 256, 4096, dtype=np.uint8).tobytes()

# a binary PLY whose one face names vertex 99 of 4
_ply_bad_index = (
    b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\n"
    b"property float y\nproperty float z\nelement face 1\n"
    b"property list uchar int vertex_indices\nend_header\n"
    + np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], "<f4").tobytes()
    + struct.pack("<B3i", 3, 0, 1, 99)
)


def _big_obj(n_vertices: int) -> bytes:
    # a strip of triangles: valid, just too many vertices for the configured cap
    n = n_vertices
    xs = np.arange(n // 2)
    v = np.concatenate([np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], 1),
                        np.stack([xs, np.ones_like(xs), np.zeros_like(xs)], 1)]).astype(float)
    m = n // 2
    f = [[i, i + 1, m + i] for i in range(m - 1)]
    return obj_bytes(Mesh(v, np.array(f), "big"))


def _chunked(c: TestClient, ctx: dict[str, Any]) -> Any:
    """A multipart upload streamed without Content-Length, passing the cap mid-way."""
    boundary = "xxBOUNDARYxx"
    limit = ctx["settings"].max_upload_bytes

    def gen() -> Iterator[bytes]:
        yield (f"--{boundary}\r\nContent-Disposition: form-data; name=\"file\"; "
               f"filename=\"huge.obj\"\r\n\r\n").encode()
        chunk = b"v 0 0 0\n" * 8192
        sent = 0
        while sent < limit + 10 * len(chunk):
            yield chunk
            sent += len(chunk)
        yield f"\r\n--{boundary}--\r\n".encode()

    return c.post(
        "/v1/meshes", content=gen(),
        headers={**A, "content-type": f"multipart/form-data; boundary={boundary}"},
    )


def _ids(ctx: dict[str, Any], *names: str) -> dict[str, str]:
    return {n: ctx[n] for n in names}


CASES: list[Case] = [
    # ------------------------------------------------------------ broken files
    Case("truncated GLB", _up(_good_glb[: len(_good_glb) // 2], "cut.glb"), 422,
         "unparseable-mesh", "truncated"),
    Case("GLB with wrong magic", _up(b"gLTF" + _good_glb[4:], "magic.glb"), 422,
         "unparseable-mesh", "magic"),
    Case("random bytes as .glb", _up(_random, "random.glb"), 422, "unparseable-mesh", "glb"),
    Case("random bytes as .obj", _up(_random, "random.obj"), 422, "unparseable-mesh", "binary"),
    Case("random bytes as .ply", _up(_random, "random.ply"), 422, "unparseable-mesh", "parse"),
    Case("random bytes as .stl", _up(_random[:83], "random.stl"), 422,
         ("unparseable-mesh", "no-faces"), "stl"),
    Case("NaN vertex", _up(b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "nan.obj"), 422,
         "non-finite-vertices", "nan"),
    Case("infinite vertex", _up(b"v inf 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "inf.obj"), 422,
         "non-finite-vertices", "infinite"),
    Case("face index out of range (PLY)", _up(_ply_bad_index, "bad.ply"), 422,
         ("face-index-out-of-range", "unparseable-mesh"), "ind"),
    Case("0 faces", _up(b"v 0 0 0\nv 1 0 0\nv 0 1 0\n", "points.obj"), 422, "no-faces",
         "faces"),
    Case("empty file", _up(b"", "empty.obj"), 422, "unparseable-mesh", "empty"),
    Case("all faces degenerate", _up(b"v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\n",
                                     "flat.obj"), 422, "degenerate-faces", "degenerate"),
    Case("gltf that is not JSON", _up(b"{not json at all", "bad.gltf"), 422,
         "unparseable-mesh", "gltf"),
    Case("unsupported extension", _up(_tet, "mesh.txt"), 422, "unsupported-format", ".txt"),
    Case("too many vertices", _up(_big_obj(24_000), "big.obj"), 413, "mesh-too-large",
         "limit"),
    Case("oversized upload (Content-Length)",
         lambda c, ctx: upload(c, A, b"v 0 0 0\n" * (ctx["settings"].max_upload_bytes // 8 + 9000),
                               "huge.obj"),
         413, "content-too-large", "limit"),
    Case("oversized upload (chunked, no Content-Length)", _chunked, 413, "content-too-large",
         "limit"),
    Case("JSON sent to the upload", _raw("/v1/meshes", b'{"file": "x"}', "application/json"),
         415, "unsupported-media-type", "multipart"),
    Case("multipart without the file field",
         lambda c, ctx: c.post("/v1/meshes", data={"name": "x"},
                               files={"other": ("a.obj", io.BytesIO(_tet))}, headers=A),
         422, "validation-error", "file"),
    # ------------------------------------------------------------ bad requests
    Case("huge JSON body", _raw("/v1/lineups", b'{"style": "' + b"x" * 200_000 + b'"}',
                                "application/json"), 413, "content-too-large", "limit"),
    Case("bad JSON", _raw("/v1/mixes", b'{"content": "a", ', "application/json"), 400,
         "invalid-json", "json"),
    Case("JSON array instead of an object", _json("/v1/mixes", [1, 2, 3]), 422,
         "validation-error", "body"),
    Case("unknown field", _json("/v1/mixes", lambda ctx: {"content": ctx["b0"],
                                                          "style": ctx["b1"], "wieghts": {}}),
         422, "validation-error", "wieghts"),
    Case("text/plain to a JSON route", _raw("/v1/mixes", b"content=a", "text/plain"), 415,
         "unsupported-media-type", "application/json"),
    Case("missing auth", _raw("/v1/mixes", b"{}", "application/json", auth={}), 401,
         "missing-credentials", "bearer"),
    Case("unknown API key", _raw("/v1/mixes", b"{}", "application/json",
                                 auth={"Authorization": "Bearer not-a-real-key-123"}),
         401, "invalid-credentials", "not valid"),
    Case("Basic instead of Bearer", _raw("/v1/mixes", b"{}", "application/json",
                                         auth={"Authorization": "Basic dXNlcjpwYXNz"}),
         401, "invalid-credentials", "bearer"),
    Case("mismatched topologies for a mix",
         _json("/v1/mixes", lambda ctx: {"content": ctx["b0"], "style": ctx["tet"],
                                         "fit": "never"}), 422,
         "topology-mismatch", "topology"),
    Case("band starts beyond the spectrum",
         _json("/v1/mixes", lambda ctx: {"content": ctx["b0"], "style": ctx["b1"],
                                         "weights": {"content_band": [0, 10],
                                                     "style_band": [5000, None]}}),
         422, "invalid-band", "spectrum"),
    Case("negative band limit",
         _json("/v1/mixes", lambda ctx: {"content": ctx["b0"], "style": ctx["b1"],
                                         "weights": {"content_band": [-3, 10]}}),
         422, "validation-error", "below mode 0"),
    Case("empty band (hi <= lo)",
         _json("/v1/lineups", lambda ctx: {"style": ctx["b0"], "prototypes": [ctx["b1"]],
                                           "weights": {"style_band": [40, 20]}}),
         422, "validation-error", "empty"),
    Case("strict band past n",
         _json("/v1/mixes", lambda ctx: {"content": ctx["b0"], "style": ctx["b1"],
                                         "weights": {"content_band": [0, 10],
                                                     "style_band": [10, 9999], "strict": True}}),
         422, "invalid-band", "beyond"),
    Case("negative gain",
         _json("/v1/preview", lambda ctx: {"content": ctx["b0"], "style": ctx["b1"],
                                           "weights": {"style_gain": -1}}),
         422, "validation-error", "style_gain"),
    Case("unknown style mesh", _json("/v1/lineups", {"style": "m_doesnotexist"}), 404,
         "mesh-not-found", "m_doesnotexist"),
    Case("line-up with both prototypes and a set",
         _json("/v1/lineups", lambda ctx: {"style": ctx["b0"], "prototypes": [ctx["b1"]],
                                           "prototype_set": "builtin"}),
         422, "invalid-request", "either"),
    Case("line-up with mismatched prototypes",
         _json("/v1/lineups", lambda ctx: {"style": ctx["b0"], "prototypes": [ctx["tet"]],
                                           "fit": "never"}),
         422, "topology-mismatch", "topology"),
    Case("basis k above n",
         _json("/v1/meshes/{b0}/basis", {"k": 5000}), 422, "invalid-k", "vertices"),
    Case("prototype set with two topologies",
         _json("/v1/prototype-sets", lambda ctx: {"name": "mixed",
                                                  "members": [ctx["b0"], ctx["tet"]]}),
         422, "topology-mismatch", "topology"),
    Case("prototype set named like the built-in one",
         _json("/v1/prototype-sets", lambda ctx: {"name": "builtin", "members": [ctx["b0"]]}),
         409, "prototype-set-exists", "built-in"),
    Case("stylization with an unknown style", _json(
        "/v1/stylizations", lambda ctx: {"content": ctx["b0"], "style": "dodecahedron"}),
         404, "mesh-not-found", "cube"),
    Case("stylization with an unknown override", _json(
        "/v1/stylizations", lambda ctx: {"content": ctx["b0"], "style": "cube",
                                         "overrides": {"iterashuns": 10}}),
         422, "invalid-overrides", "iterashuns"),
    Case("stylization with an out-of-range override", _json(
        "/v1/stylizations", lambda ctx: {"content": ctx["b0"], "style": "cube",
                                         "overrides": {"layer": "L9", "iterations": -1}}),
         422, "invalid-overrides", "layer"),
    # issue 9: parameters that passed the API and then failed in the worker
    Case("stylization with an infinite weight", _json(
        "/v1/stylizations", lambda ctx: {"content": ctx["b0"], "style": "cube",
                                         "overrides": {"style_weight": "Infinity"}}),
         422, "invalid-overrides", "style_weight"),
    Case("stylization on a device outside the allow-list", _json(
        "/v1/stylizations", lambda ctx: {"content": ctx["b0"], "style": "cube",
                                         "overrides": {"device": "meta"}}),
         422, "invalid-overrides", "device"),
    Case("stylization too long for its time limit", _json(
        "/v1/stylizations", lambda ctx: {"content": ctx["b0"], "style": "cube",
                                         "overrides": {"iterations": 5000,
                                                       "target_faces": 20000}}),
         422, "stylization-too-long", "iterations"),
    # issue 20: explicit per-mode weights that are not numbers, refused at submit (the
    # worker would have made a NaN mesh of them)
    Case("mix with a NaN explicit content weight", _json_literals(
        "/v1/mixes", lambda ctx: {"content": ctx["b0"], "style": ctx["b1"],
                                  "weights": {"content_weights": [1.0, float("nan")]}}),
         422, "validation-error", "content_weights: weight 1 is NaN"),
    Case("line-up with an infinite explicit style weight", _json_literals(
        "/v1/lineups", lambda ctx: {"style": ctx["b0"], "prototypes": [ctx["b1"], ctx["b2"]],
                                    "fit": "never",
                                    "weights": {"style_weights": [0.5, float("inf")]}}),
         422, "validation-error", "style_weights: weight 1 is Infinity"),
    Case("preview with a -Infinity explicit style weight", _json_literals(
        "/v1/preview", lambda ctx: {"content": ctx["b0"], "style": ctx["b1"],
                                    "weights": {"style_weights": [float("-inf")]}}),
         422, "validation-error", "weight 0 is -Infinity"),
    Case("mix with a gain of 1e300", _json(
        "/v1/mixes", lambda ctx: {"content": ctx["b0"], "style": ctx["b1"],
                                  "weights": {"style_gain": 1e300}}),
         422, ("invalid-band", "validation-error"), "style_gain"),
    Case("cubic stylization with another style than the cube", _json(
        "/v1/stylizations", lambda ctx: {"content": ctx["b0"], "style": "icosahedron",
                                         "method": "cubic"}),
         422, "invalid-request", "cube style only"),
    Case("cubic stylization with a neural override", _json(
        "/v1/stylizations", lambda ctx: {"content": ctx["b0"], "style": "cube",
                                         "method": "cubic", "overrides": {"layer": "L2"}}),
         422, "invalid-overrides", "layer"),
    Case("stylization with the method inside the overrides", _json(
        "/v1/stylizations", lambda ctx: {"content": ctx["b0"], "style": "cube",
                                         "overrides": {"method": "cubic"}}),
         422, "invalid-overrides", "method"),
    Case("stylization with an unknown preset", _json(
        "/v1/stylizations", lambda ctx: {"content": ctx["b0"], "style": "cube",
                                         "overrides": {"preset": "loud"}}),
         422, "invalid-overrides", "preset"),
    Case("Idempotency-Key reused with another body",
         lambda c, ctx: c.post("/v1/mixes", json={"content": ctx["b0"], "style": ctx["b2"],
                                                  "weights": {"content_band": [0, 8],
                                                              "style_band": [8, None]}},
                               headers={**A, "Idempotency-Key": ctx["idem"]}),
         422, "idempotency-key-reused", "different"),
    Case("unknown job id", lambda c, ctx: c.get("/v1/jobs/j_nope", headers=A), 404,
         "job-not-found", "j_nope"),
    Case("path traversal in an id", lambda c, ctx: c.get("/v1/meshes/..%2F..%2Fetc", headers=A),
         404, ("mesh-not-found", "not-found"), "no"),
    Case("download in an unknown format",
         lambda c, ctx: c.get(f"/v1/meshes/{ctx['b0']}/download", params={"format": "fbx"},
                              headers=A), 422, "validation-error", "format"),
    Case("wrong method", lambda c, ctx: c.put("/v1/jobs", headers=A), 405,
         "method-not-allowed", "allowed"),
]


@pytest.fixture(scope="module", autouse=True)
def _cancel_leftovers(client: TestClient) -> Iterator[None]:
    yield
    cancel_queued(client)  # no worker runs here; a later module's worker need not either


@pytest.fixture(scope="module")
def ctx(client: TestClient, api_settings, blobs) -> dict[str, Any]:  # noqa: ANN001
    tet = upload(client, A, _tet, "tet.obj").json()["id"]
    idem = "idem-" + os.urandom(4).hex()
    weights = {"content_band": [0, 8], "style_band": [8, None]}
    first = client.post("/v1/mixes", json={"content": blobs[0]["id"], "style": blobs[1]["id"],
                                           "weights": weights},
                        headers={**A, "Idempotency-Key": idem})
    assert first.status_code == 202, first.text
    return {"settings": api_settings, "tet": tet, "idem": idem,
            **{f"b{i}": b["id"] for i, b in enumerate(blobs)}}


def test_there_are_at_least_25_cases() -> None:
    assert len(CASES) >= 25


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input_is_a_helpful_problem(client: TestClient, ctx: dict[str, Any], case: Case
                                        ) -> None:
    r = case.send(client, ctx)
    assert r.status_code == case.status, (r.status_code, r.text[:500])
    assert r.headers["content-type"].startswith(PROBLEM), r.headers["content-type"]
    body = r.json()
    for field in ("type", "title", "status", "detail", "code"):
        assert field in body, body
    assert body["status"] == case.status
    codes = (case.code,) if isinstance(case.code, str) else case.code
    assert body["code"] in codes, body
    assert body["type"] == f"/problems/{body['code']}"
    assert case.word.lower() in body["detail"].lower(), body["detail"]
    if case.status == 401:
        assert r.headers["www-authenticate"].startswith("Bearer")


def test_service_unaffected_after_the_bad_inputs(client: TestClient, blobs) -> None:  # noqa: ANN001
    assert client.get("/readyz").json()["status"] == "ready"
    good = upload(client, A, obj_bytes(sphere_family(1, seed=1234)[0]), "fine.obj")
    assert good.status_code == 201
    r = client.post("/v1/mixes", json={"content": blobs[0]["id"], "style": blobs[1]["id"],
                                       "weights": {"content_band": [0, 4],
                                                   "style_band": [4, None]}}, headers=A)
    assert r.status_code == 202 and r.json()["status"] in ("queued", "succeeded", "running")
