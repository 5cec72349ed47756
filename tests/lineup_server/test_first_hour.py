"""The first hour (issue 21): every command and config the README and docs/api.md show
runs as written, against a ``lineup serve`` this test starts on free ports.

* the ``bash`` / ``sh`` blocks of docs/api.md (the curl walk-through, the webhook) run
  as one script in a fresh folder, with ``set -o pipefail`` and an ``ERR`` trap: a
  command that exits non-zero anywhere is a failure (``curl`` gets ``--fail-with-body``,
  so an HTTP error answer is one too); the variables the docs define (``LINEUP``,
  ``KEY``, ``HOOK``) come from the environment, as the docs' ``${VAR:-...}`` lines allow;
* every ``lineup ...`` line of README.md's blocks parses with the real ``lineup``
  parser and reads only files an earlier line (or the user: "your car") made. Running
  them as written is minutes of CPU (a neural stylization alone is ~1-8 min on 2 cores),
  so that run is opt-in: ``LINEUP_FIRST_HOUR_FULL=1`` runs README.md's blocks too, in
  the same folder, before docs/api.md's (each command also has its own test under
  tests/lineup/);
* what cannot run here is skipped by name, each with its reason (:data:`SKIPPED`): the
  installers, the whole test suite, Docker, and the commands that start a server that
  runs until stopped (this test's own ``serve`` stands for them);
* the webhook of the walk-through is delivered to a receiver this test runs on
  127.0.0.1 (``LINEUP_WEBHOOK_ALLOWED_NETWORKS`` allows it) and its signature checked
  with ``lineup_client.verify_webhook``; the Python client example of docs/api.md runs;
* docker-compose.yml's environment, as ``docker compose config`` resolves it, goes
  through the real :class:`jobs.config.Settings` loader; every documented
  ``LINEUP_API_KEYS`` value is accepted, and a config the service cannot accept stops
  ``lineup api`` with one line and no traceback.
"""

from __future__ import annotations

import http.server
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from jobs.config import API_KEYS_EXAMPLE, Settings
from lineup_server.embedded import free_port

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
VENV_BIN = Path(sys.executable).parent
KEY = "lk_first-hour-" + uuid.uuid4().hex
#: the opt-in run of README.md's commands as written (minutes; see the docstring)
FULL = os.environ.get("LINEUP_FIRST_HOUR_FULL") == "1"
PAGES = ("README.md", "docs/api.md") if FULL else ("docs/api.md",)
#: what the README's commands write (checked when they ran)
README_OUTPUTS = ("lineup-demo/lineup.glb", "out.glb", "mixed.ply", "sedan-cube.glb",
                  "sedan-cubic.glb", "my-car.obj")

#: what the docs show but this test does not run, and why (the wrappers print it)
SKIPPED = {
    "install": "installs the project (minutes, needs the network): this test runs in the "
               "installed checkout",
    "pytest": "the whole test suite: CI runs it beside this test",
    "docker": "needs a Docker engine (docker-compose.yml is checked with `compose config`)",
    "server": "starts a server that runs until stopped: this test's own `lineup serve "
              "--port P --redis-port Q` stands for it (serve --demo: "
              "tests/service/test_cli_logging.py)",
}

#: ``lineup`` / ``.venv/bin/lineup`` / ``.venv/bin/python``: the real ones, except the
#: skipped commands (a server, the test suite), which print why and exit 0
WRAPPER = """#!{python}
import os, sys
args = sys.argv[1:]
tool = {tool!r}
def skip(why):
    with open(os.environ["FIRST_HOUR_SKIPS"], "a") as f:
        f.write(f"{{why}}: {{os.path.basename(sys.argv[0])}} {{' '.join(args)}}\\n")
    sys.exit(0)
if tool == "lineup" and args[:1] in (["serve"], ["api"], ["worker"]) \\
        and "--print-key" not in args:
    skip("server")
if tool == "python" and args[:2] == ["-m", "pytest"]:
    skip("pytest")
real = {real!r}
os.execv(real, [real, *args])
"""

PRELUDE = r"""
set -o pipefail -o errtrace
trap 'echo "block $BLOCK: exit $?: $BASH_COMMAND" >> "$FIRST_HOUR_FAILS"' ERR
curl() { command curl --fail-with-body "$@"; }
_skip() { echo "$1: $2" >> "$FIRST_HOUR_SKIPS"; }
bash() {
  if [ "${1:-}" = scripts/install.sh ]; then _skip install "bash $*"; else command bash "$@"; fi
}
pip() { _skip install "pip $*"; }
docker() { _skip docker "docker $*"; }
docker-compose() { _skip docker "docker-compose $*"; }
"""


def shell_blocks(page: str) -> list[str]:
    """The fenced ``bash`` / ``sh`` blocks of a page, in order."""
    text = (REPO / page).read_text()
    return re.findall(r"^```(?:bash|sh)\n(.*?)^```", text, flags=re.S | re.M)


def python_blocks(page: str) -> list[str]:
    text = (REPO / page).read_text()
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


# ---------------------------------------------------------------------- the served instance


class Receiver(http.server.ThreadingHTTPServer):
    """A webhook receiver on 127.0.0.1: records every POST, answers 204."""

    def __init__(self) -> None:
        self.calls: list[tuple[dict[str, str], bytes]] = []
        outer = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_POST(self) -> None:  # noqa: N802 - the stdlib's name
                body = self.rfile.read(int(self.headers.get("content-length") or 0))
                outer.calls.append(({k.lower(): v for k, v in self.headers.items()}, body))
                self.send_response(204)
                self.end_headers()

            def log_message(self, *args: object) -> None:
                pass

        super().__init__(("127.0.0.1", 0), Handler)
        threading.Thread(target=self.serve_forever, daemon=True).start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.server_address[1]}/hook"


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("LINEUP_")}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.update(extra)
    return env


@pytest.fixture(scope="module")
def receiver() -> Iterator[Receiver]:
    r = Receiver()
    yield r
    r.shutdown()


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, str]]:
    """``python -m lineup_server serve --port P --redis-port Q`` with a key from its env."""
    tmp = tmp_path_factory.mktemp("first-hour-serve")
    port, redis_port = free_port(), free_port()
    env = _clean_env(LINEUP_CACHE_DIR=str(tmp / "data"), LINEUP_API_KEYS=f"{KEY}=first-hour",
                     LINEUP_WEBHOOK_ALLOWED_NETWORKS="127.0.0.1/32")
    log = open(tmp / "serve.log", "wb")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(  # noqa: S603 - our own command
        # the console a person reads (a terminal's default; a pipe's is JSON lines)
        [sys.executable, "-m", "lineup_server", "serve", "--port", str(port),
         "--redis-port", str(redis_port), "--log-format", "text"],
        env=env, stdout=log, stderr=subprocess.STDOUT, cwd=tmp, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None, (tmp / "serve.log").read_text()
            try:
                if httpx.get(f"{base}/readyz", timeout=2).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, (tmp / "serve.log").read_text()
            time.sleep(0.3)
        yield {"LINEUP": base, "KEY": KEY, "log": str(tmp / "serve.log"),
               "redis_port": str(redis_port)}
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(10)
        log.close()


def _user_folder(tmp: Path) -> tuple[Path, dict[str, str]]:
    """A folder as a user's after the quick start: ``.venv/bin`` (the installed tools, the
    skipped commands wrapped) and the user's own car as STL and STEP."""
    work = tmp / "work"
    (work / ".venv" / "bin").mkdir(parents=True)
    bin_dir = tmp / "bin"
    bin_dir.mkdir()
    real_lineup = shutil.which("lineup", path=str(VENV_BIN)) or str(VENV_BIN / "lineup")
    for folder, tool, real in ((bin_dir, "lineup", real_lineup),
                               (work / ".venv" / "bin", "lineup", real_lineup),
                               (work / ".venv" / "bin", "python", sys.executable)):
        path = folder / tool
        path.write_text(WRAPPER.format(python=sys.executable, tool=tool, real=real))
        path.chmod(0o755)
    # "your car": another connectivity than the family's, Z-up in millimetres
    from lineup import cars
    from lineup.fit import synthetic
    from lineup.meshio import save_mesh

    case = synthetic.remesh(cars.car("rally"), "subdivide,decimate:0.3,shuffle,zup_mm")
    save_mesh(case.mesh, work / "my-cad-car.stl")
    try:
        from tests import cad_shapes

        (work / "my-car.step").write_bytes(cad_shapes.step_bytes(cad_shapes.car()))
    except ImportError:  # pragma: no cover - the cad extra is part of the install
        pytest.fail("the README's install includes the cad extra: OCP must import")
    fails, skips = tmp / "fails.txt", tmp / "skips.txt"
    fails.touch()
    skips.touch()
    env = {"PATH": os.pathsep.join([str(bin_dir), str(VENV_BIN), os.environ["PATH"]]),
           "FIRST_HOUR_FAILS": str(fails), "FIRST_HOUR_SKIPS": str(skips),
           "MPLBACKEND": "Agg"}
    return work, env


def _run_page(
    page: str, work: Path, env: dict[str, str], timeout: float
) -> subprocess.CompletedProcess[str]:
    script = [PRELUDE]
    for i, block in enumerate(shell_blocks(page), start=1):
        script.append(f"BLOCK='{page} #{i}'\n{block}\n")
    path = work.parent / f"{Path(page).stem}.sh"
    path.write_text("\n".join(script))
    return subprocess.run(["bash", str(path)], cwd=work, env=env, capture_output=True,  # noqa: S603,S607
                          text=True, timeout=timeout)


@pytest.mark.slow
def test_the_api_walk_through_runs_as_written(
    served: dict[str, str], receiver: Receiver, tmp_path: Path
) -> None:
    work, extra = _user_folder(tmp_path)
    env = _clean_env(**extra, LINEUP=served["LINEUP"], KEY=served["KEY"], HOOK=receiver.url)
    env.pop("LINEUP_CACHE_DIR", None)
    env["LINEUP_CACHE_DIR"] = str(tmp_path / "cli-cache")  # the library CLI's own cache
    outputs = []
    for page in PAGES:
        run = _run_page(page, work, env, timeout=1500)
        outputs.append(f"--- {page}: rc {run.returncode}\n{run.stdout[-3000:]}\n"
                       f"{run.stderr[-3000:]}")
    fails = Path(env["FIRST_HOUR_FAILS"]).read_text().strip()
    assert not fails, f"documented commands failed:\n{fails}\n" + "\n".join(outputs)
    skips = Path(env["FIRST_HOUR_SKIPS"]).read_text().splitlines()
    assert {line.split(":", 1)[0] for line in skips} <= set(SKIPPED), skips
    print("skipped, with their reasons:\n" + "\n".join(
        f"  {line}  -- {SKIPPED[line.split(':', 1)[0]]}" for line in skips))

    # what the commands made: the walk-through's downloads (and the README's CLI outputs)
    for name in ("cars/gt.obj", "lineup.glb", "suv.obj", *(README_OUTPUTS if FULL else ())):
        assert (work / name).is_file() and (work / name).stat().st_size > 0, name
    assert (work / "lineup.glb").read_bytes()[:4] == b"glTF"

    # the walk-through's webhook reached the receiver, signed with its secret
    assert receiver.calls, "no webhook delivery reached the receiver"
    headers, body = receiver.calls[0]
    assert {"webhook-id", "webhook-timestamp", "webhook-signature"} <= set(headers)
    event = json.loads(body)
    assert event["type"] == "job.succeeded" and event["data"]["status"] == "succeeded"

    # the Python client example of docs/api.md, in the same folder
    for i, code in enumerate(python_blocks("docs/api.md")):
        if "LineupClient(" not in code or "example.com" in code:  # a placeholder server
            continue
        run = subprocess.run([sys.executable, "-c", code], cwd=work, env=env,  # noqa: S603
                             capture_output=True, text=True, timeout=600)
        assert run.returncode == 0, f"python block {i}:\n{run.stdout}\n{run.stderr}"
    assert (work / "lineup-client.glb").read_bytes()[:4] == b"glTF"

    # the walk-through's "or a STEP / IGES model": the served install reads CAD (the
    # README's install has the cad extra), tessellated at the documented tolerance
    up = httpx.post(f"{served['LINEUP']}/v1/meshes", timeout=120,
                    headers={"Authorization": f"Bearer {served['KEY']}"},
                    files={"file": ("my-car.step", (work / "my-car.step").read_bytes())},
                    data={"cad_tolerance": "2"})
    assert up.status_code in (200, 201), up.text
    rec = up.json()
    assert rec["n_vertices"] > 0 and rec.get("cad_report"), rec


def readme_lineup_commands() -> list[list[str]]:
    """The ``lineup ...`` command lines of README.md's shell blocks (``.venv/bin/lineup``
    too), as argument lists, without their comments."""
    import shlex

    out = []
    for block in shell_blocks("README.md"):
        for line in block.splitlines():
            for part in re.split(r"&&|;", line.split(" #", 1)[0]):
                words = shlex.split(part)
                if words and words[0] in ("lineup", ".venv/bin/lineup"):
                    out.append(words[1:])
    return out


#: what the user brings (the README says "your car"): the rest an earlier line writes
USER_FILES = {"my-cad-car.stl", "my-car.step"}


def test_every_readme_lineup_command_parses_and_reads_what_an_earlier_one_wrote() -> None:
    from lineup.cars import PROTOTYPE_NAMES, STYLE_NAMES
    from lineup.cli import build_parser, command_of
    from lineup_server.cli import add_server_commands

    commands = readme_lineup_commands()
    assert {c[0] for c in commands} >= {"serve", "demo", "cars", "lineup", "mix", "stylize",
                                        "fit"}, commands
    written: set[str] = set(USER_FILES)
    for argv in commands:
        args = build_parser(command_of(argv), extra_commands=(add_server_commands,)
                            ).parse_args(argv)
        for name in ("mesh", "content", "style"):
            for value in _as_list(getattr(args, name, None)):
                v = str(value)
                if v in (*PROTOTYPE_NAMES, *STYLE_NAMES, "cube", "octahedron",
                         "decahedron", "icosahedron"):
                    continue
                assert v in written or any(v.startswith(f"{d}/") for d in written), (
                    f"`lineup {' '.join(argv)}` reads {v}, which no earlier line writes")
        for name in ("out",):
            for value in _as_list(getattr(args, name, None)):
                written.add(str(value))


def _as_list(value: object) -> list[object]:
    if value is None or isinstance(value, bool):
        return []
    return list(value) if isinstance(value, list | tuple) else [value]


def test_a_band_past_the_spectrum_is_clamped_and_reported(served: dict[str, str]) -> None:
    from lineup import cars
    from lineup.meshio import export_mesh
    from lineup_client import LineupClient

    with LineupClient(served["LINEUP"], served["KEY"], timeout=60) as lc:
        style = lc.upload_mesh(export_mesh(cars.car("gt"), "obj"), filename="gt.obj")
        n = style["n_vertices"]
        job = lc.wait(lc.create_lineup(style["id"], prototype_set="builtin", weights={
            "content_band": [0, 60], "style_band": [60, 99999]}), timeout=900)
        assert job["result"]["extra"]["weights_clamped"] == {"style_band": [60, n]}
        plain = lc.wait(lc.create_lineup(style["id"], prototype_set="builtin", weights={
            "content_band": [0, 60], "style_band": [60, None]}), timeout=900)
        assert "weights_clamped" not in plain["result"]["extra"]
    strict = httpx.post(f"{served['LINEUP']}/v1/lineups", headers={
        "Authorization": f"Bearer {served['KEY']}"}, json={
        "style": style["id"], "weights": {"style_band": [60, 99999], "strict": True}})
    assert strict.status_code == 422 and strict.json()["code"] == "invalid-band"


def test_the_serve_console_is_one_line_per_event(served: dict[str, str]) -> None:
    text = Path(served["log"]).read_text()
    url = f"redis://127.0.0.1:{served['redis_port']}/0"
    assert url in text  # its Redis URL printed, and a client can watch it there
    from redis import Redis

    assert Redis.from_url(url, socket_connect_timeout=5).ping()
    assert "SecurityWarning" not in text and "-------------- " not in text  # no banner
    print(text)
    lines = [line for line in text.splitlines() if line.strip()]
    events = [line for line in lines if re.match(r"\d\d:\d\d:\d\d \S+ ", line)]
    assert not [line for line in lines if line.startswith("{")]  # no JSON in text mode
    assert "%|" not in text  # no progress bars (those are the demo client's)
    # the jobs the walk-through ran: started, and succeeded with their time
    assert any(re.search(r"job j_\w+ \(lineup\) started", line) for line in events), text
    assert any(re.search(r"job j_\w+ succeeded in \d+\.\d+ s", line) for line in events), text


# ---------------------------------------------------------------------- configs


def documented_api_keys() -> list[str]:
    """Every LINEUP_API_KEYS="..." value in the README, docs/ and docker-compose.yml."""
    found = []
    pages = [REPO / "README.md", REPO / "docker-compose.yml", *sorted((REPO / "docs").glob("*.md"))]
    for path in pages:
        # not the transcripts of a refused config ("$ LINEUP_API_KEYS=... lineup api")
        found += re.findall(r'(?<!\$ )LINEUP_API_KEYS="([^"$]+)"', path.read_text())
    return found


def documented_refusals() -> list[tuple[str, str, str, str]]:
    """The transcripts of docs/cli.md that show a refused config: ``(variable, value,
    command, the one line it prints)``."""
    return re.findall(r'^\$ (LINEUP_\w+)="([^"]*)" lineup (\w+)\n(lineup \w+: error: .*)$',
                      (REPO / "docs" / "cli.md").read_text(), flags=re.M)


def test_every_documented_api_key_config_is_accepted() -> None:
    keys = documented_api_keys()
    assert keys and API_KEYS_EXAMPLE in keys
    for value in keys:
        if value.startswith("key=tenant") or "..." in value:  # the format, an elided key
            continue
        assert Settings(api_keys=value).api_key_map(), value


def _compose() -> list[str]:
    for cmd in (["docker", "compose"], ["docker-compose"]):
        if shutil.which(cmd[0]) and subprocess.run(
                [*cmd, "version"], capture_output=True, timeout=30).returncode == 0:
            return cmd
    pytest.skip("neither `docker compose` nor docker-compose is installed")


def test_compose_environment_goes_through_the_real_settings_loader(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    yaml = pytest.importorskip("yaml")
    cmd = _compose()
    env = {k: v for k, v in os.environ.items() if not k.startswith(("LINEUP_", "MINIO_"))}
    # without LINEUP_API_KEYS compose refuses to start, saying what to set
    bare = subprocess.run([*cmd, "-f", "docker-compose.yml", "config"], cwd=REPO, env=env,  # noqa: S603
                          capture_output=True, text=True, timeout=60)
    assert bare.returncode != 0 and "set LINEUP_API_KEYS, e.g." in bare.stderr
    example = re.search(r"e\.g\. LINEUP_API_KEYS=(\S+)", bare.stderr)
    assert example, bare.stderr
    env["LINEUP_API_KEYS"] = example.group(1)  # the value its own message suggests
    out = subprocess.run([*cmd, "-f", "docker-compose.yml", "config"], cwd=REPO, env=env,  # noqa: S603
                         capture_output=True, text=True, timeout=60, check=True).stdout
    doc = yaml.safe_load(out)
    for name in ("api", "worker"):
        environment = doc["services"][name]["environment"]
        for k in [k for k in os.environ if k.startswith("LINEUP_")]:
            monkeypatch.delenv(k)
        for k, v in environment.items():
            monkeypatch.setenv(k, str(v))
        s = Settings(_env_file=None)  # the real loader, from the environment only
        assert s.api_key_map() and s.json_log_lines
        assert s.visibility_timeout > s.task_time_limit
    ports = doc["services"]["api"]["ports"]
    assert all(str(p.get("host_ip", "")) == "127.0.0.1" if isinstance(p, dict)
               else str(p).startswith("127.0.0.1:") for p in ports), ports


def test_a_config_the_service_cannot_accept_is_one_line_not_a_traceback(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
) -> None:
    from jobs.config import get_settings
    from lineup_server.cli import main

    cases = {
        "LINEUP_API_KEYS": "key1=tenant-a,key2=tenant-b",  # the keys the docs once showed
        "LINEUP_PORT": "http",
        "LINEUP_VISIBILITY_TIMEOUT": "60",
        "LINEUP_WEBHOOK_ALLOWED_NETWORKS": "10.0.0.0/33",
    }
    runs = [(var, value, "api") for var, value in cases.items()]
    # the worker and serve read the same Settings: one case each is enough
    runs += [("LINEUP_API_KEYS", cases["LINEUP_API_KEYS"], c) for c in ("worker", "serve")]
    shown = {(v, val, c): line for v, val, c, line in documented_refusals()}
    assert shown
    runs += list(shown)
    # in this process (the console script's main; an exception would end the test):
    # an interpreter start per case would be most of this test's time
    for k in [k for k in os.environ if k.startswith("LINEUP_")]:
        monkeypatch.delenv(k)
    try:
        for var, value, command in runs:
            monkeypatch.setenv(var, value)
            assert main([command]) == 2, (var, command)
            monkeypatch.delenv(var)
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1, err
            assert err.startswith(f"lineup {command}: error: {var}") and "e.g. LINEUP_" in err
            if (var, value, command) in shown:
                assert err == shown[var, value, command]  # the docs show what it prints
    finally:
        get_settings.cache_clear()
    # and once as the process a user starts: exit status 2, one line, no traceback
    run = subprocess.run([sys.executable, "-m", "lineup_server", "serve"],  # noqa: S603
                         env=_clean_env(LINEUP_API_KEYS=cases["LINEUP_API_KEYS"]),
                         capture_output=True, text=True, timeout=120, cwd=REPO)
    err = run.stderr.strip()
    assert run.returncode == 2 and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("lineup serve: error: LINEUP_API_KEYS: "), err


def test_documented_keys_start_the_api(tmp_path: Path) -> None:
    port = free_port()
    env = _clean_env(LINEUP_API_KEYS=API_KEYS_EXAMPLE, LINEUP_CACHE_DIR=str(tmp_path),
                     LINEUP_NAMESPACE=f"first-hour-{uuid.uuid4().hex[:8]}",
                     LINEUP_REGISTER_BUILTIN="false", LINEUP_API_REAPER="false")
    proc = subprocess.Popen([sys.executable, "-m", "lineup_server", "api", "--port", str(port)],  # noqa: S603
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while True:
            assert proc.poll() is None, proc.stdout.read().decode() if proc.stdout else ""
            try:
                r = httpx.get(f"http://127.0.0.1:{port}/v1/prototype-sets", timeout=2, headers={
                    "Authorization": f"Bearer {API_KEYS_EXAMPLE.split('=', 1)[0]}"})
                break
            except httpx.HTTPError:
                assert time.monotonic() < deadline
                time.sleep(0.3)
        assert r.status_code == 200, r.text
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def test_mix_weights_say_which_bands_were_clamped() -> None:
    from lineup.spectral.weights import MixWeights

    w = MixWeights(content_band=(0, 60), style_band=(60, 99999))
    assert w.clamped(6082) == {"style_band": [60, 6082]}
    assert MixWeights(content_band=(0, 9000), style_band=(9000, None)).clamped(6082) == {
        "content_band": [0, 6082]}
    assert MixWeights().clamped(6082) == {}  # [100, 3000) fits
    assert MixWeights(style_band=(100, 6082)).clamped(6082) == {}  # exactly the top


@pytest.mark.parametrize("command", ["api", "serve"])
def test_the_server_commands_say_where_they_listen(
    command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from lineup_server.cli import main

    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--host" in text and "127.0.0.1: this machine only" in text and "LINEUP_HOST" in text
    assert "LINEUP_PORT, else 8000" in text
    if command == "serve":
        assert "--redis-port" in text and "its URL is printed" in text
