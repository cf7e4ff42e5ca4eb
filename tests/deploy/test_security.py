"""The secured bus for real: deploy/zenoh/secure-router.json5 with mutual TLS and access control.

A router is started from the shipped config on a free loopback port with freshly generated
certificates (tools/make_certs.sh into a temp dir); clients connect with the shipped
secure-client-<service>.json5 files. Every check goes through real Zenoh sessions.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import pytest
import zenoh

from hanging import keys
from hanging.bus import (BusConfig, RequestError, Runtime, open_session, router_config,
                         zenoh_config)
from hanging.schema import Action, ActionResult
from hanging.subjects import SUBJECTS
from hanging.testing import free_port, wait_until

pytestmark = pytest.mark.bus

REPO = Path(__file__).resolve().parents[2]
ZENOH_DIR = REPO / "deploy" / "zenoh"
ROBOT = "sim_0"
# The shipped identities, plus one the router has never heard of (signed by the same CA).
IDENTITIES = ("sim", "perception", "reasoning", "part_learning", "pose_solver", "supervisor",
              "operator", "intruder")


def make_certs(out: Path) -> Path:
    if shutil.which("openssl") is None:
        pytest.skip("tools/make_certs.sh needs the openssl command")
    env = {**os.environ, "HANGING_CERT_IDENTITIES": " ".join(IDENTITIES)}
    subprocess.run(["bash", str(REPO / "tools" / "make_certs.sh"), str(out)], env=env,
                   check=True, capture_output=True, timeout=60)
    return out


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    return make_certs(tmp_path_factory.mktemp("certs"))


@pytest.fixture(scope="module")
def rogue_certs(tmp_path_factory) -> Path:
    """The same names, issued by a different CA (what an attacker can make for himself)."""
    return make_certs(tmp_path_factory.mktemp("rogue_certs"))


def _json(value) -> str:
    return json.dumps(value)


@pytest.fixture(scope="module")
def router(certs):
    endpoint = f"tls/127.0.0.1:{free_port()}"
    tls = "transport/link/tls/"
    cfg = BusConfig(mode="router", connect=(), listen=(endpoint,),
                    config_file=str(ZENOH_DIR / "secure-router.json5"),
                    overrides=(
                        (tls + "root_ca_certificate", _json(str(certs / "ca.pem"))),
                        (tls + "listen_certificate", _json(str(certs / "router.pem"))),
                        (tls + "listen_private_key", _json(str(certs / "router.key"))),
                        (tls + "connect_certificate", _json(str(certs / "router.pem"))),
                        (tls + "connect_private_key", _json(str(certs / "router.key"))),
                    ))
    with open_session(cfg):
        yield endpoint


def client_config(endpoint: str, name: str, certs: Path, config_of: str = "",
                  trusted_ca: Path | None = None) -> BusConfig:
    """The shipped client config of ``config_of`` (default: ``name``), with ``name``'s cert.

    ``trusted_ca``: the CA the client checks the router against (default: ``certs``' own).
    """
    tls = "transport/link/tls/"
    return BusConfig(
        mode="", connect=(endpoint,), listen=(),
        config_file=str(ZENOH_DIR / f"secure-client-{config_of or name}.json5"),
        overrides=(
            (tls + "root_ca_certificate", _json(str(trusted_ca or certs / "ca.pem"))),
            (tls + "connect_certificate", _json(str(certs / f"{name}.pem"))),
            (tls + "connect_private_key", _json(str(certs / f"{name}.key"))),
            # Fail fast instead of retrying forever: a refused link must surface here.
            ("connect/timeout_ms", "3000"),
            ("connect/exit_on_failure", "true"),
        ),
        robot=ROBOT)


@pytest.fixture
def connect(router, certs):
    """connect(name) -> a client session with ``name``'s certificate; all closed afterwards."""
    sessions: list[zenoh.Session] = []

    def _connect(name: str) -> zenoh.Session:
        config_of = name if (ZENOH_DIR / f"secure-client-{name}.json5").exists() else "operator"
        session = open_session(client_config(router, name, certs, config_of))
        sessions.append(session)
        return session

    yield _connect
    for session in reversed(sessions):
        session.close()


class Received:
    """Payloads a subscriber got, as a set of bytes."""

    def __init__(self):
        self.payloads: list[bytes] = []

    def __call__(self, sample) -> None:
        self.payloads.append(sample.payload.to_bytes())

    def has(self, payload: bytes) -> bool:
        return payload in self.payloads


def publish_until_received(session, key: str, got: Received, tag: str) -> bool:
    """Put numbered payloads until one arrives: the route is up (declarations propagate)."""
    n = 0

    def attempt() -> bool:
        nonlocal n
        n += 1
        session.put(key, f"{tag}:{n}".encode())
        time.sleep(0.05)
        return any(p.startswith(f"{tag}:".encode()) for p in got.payloads)

    return wait_until(attempt, timeout=10.0, period=0.0)


def wrote(got: Received, tag: str) -> bool:
    return any(p.startswith(f"{tag}:".encode()) for p in got.payloads)


def try_publish(owner, writer, reader, key: str) -> bool:
    """Does ``writer``'s put on ``key`` reach ``reader``?

    The key's legitimate owner first proves the route is up, the writer puts, then the owner
    puts an end marker: once the marker has arrived, anything the router let through from
    the writer has arrived too.
    """
    got = Received()
    sub = reader.declare_subscriber(key, got)
    try:
        assert publish_until_received(owner, key, got, "owner"), f"owner cannot publish {key}"
        for i in range(5):
            writer.put(key, f"writer:{i}".encode())
        owner.put(key, b"end")
        assert wait_until(lambda: got.has(b"end"), timeout=5.0)
        time.sleep(0.3)
        return wrote(got, "writer")
    finally:
        sub.undeclare()


# --- publish: only a key's owner may write it --------------------------------------------

def test_sim_frame_reaches_perception(connect):
    sim, perception = connect("sim"), connect("perception")
    got = Received()
    perception.declare_subscriber(keys.frames(ROBOT), got)
    assert publish_until_received(sim, keys.frames(ROBOT), got, "sim")


def test_frame_published_by_perception_reaches_no_one(connect):
    sim, perception, part_learning = connect("sim"), connect("perception"), connect("part_learning")
    assert not try_publish(sim, perception, part_learning, keys.frames(ROBOT))


SERVICES = ("sim", "perception", "reasoning", "part_learning", "pose_solver")
READS = [(subject, reader) for subject in SUBJECTS if subject.kind != "request/reply"
         for reader in subject.readers.split(", ") if reader in SERVICES]


@pytest.mark.parametrize("subject, reader", READS,
                         ids=[f"{r}<-{s.build(ROBOT).split('/', 3)[3]}" for s, r in READS])
def test_every_service_gets_what_the_registry_says_it_reads(connect, subject, reader):
    """docs/keyspace.md's readers are what the router lets through (the robot description
    had reached none of its three readers here)."""
    key = subject.build(ROBOT)
    got = Received()
    connect(reader).declare_subscriber(key, got)
    assert publish_until_received(connect(subject.writer), key, got, "w"), f"{reader} gets no {key}"


@pytest.mark.parametrize("writer, key_name", [
    ("sim", "frames"), ("reasoning", "frames"), ("operator", "frames"), ("intruder", "frames"),
    ("perception", "triples"), ("reasoning", "triples"),
    ("perception", "masks"), ("sim", "masks"),
    ("reasoning", "queries"), ("perception", "queries"),
    ("part_learning", "models"), ("perception", "models"),
    ("reasoning", "concepts"), ("part_learning", "beliefs"), ("operator", "goal_status"),
])
def test_only_the_owner_of_a_key_may_publish_it(connect, writer, key_name):
    key = getattr(keys, key_name)(ROBOT)
    owner = keys.parse_data_key(key).service
    # The operator identity reads every data key: a neutral witness for every writer.
    reader = connect("operator")
    owner_session = connect(owner)
    writer_session = owner_session if writer == owner else connect(writer)
    arrived = try_publish(owner_session, writer_session, reader, key)
    assert arrived == (writer == owner), f"{writer} on {key}: arrived={arrived}"


def test_ground_truth_reaches_the_operator_but_never_the_agent(connect):
    sim, operator, perception = connect("sim"), connect("operator"), connect("perception")
    key = keys.ground_truth(ROBOT)
    to_agent, to_operator = Received(), Received()
    perception.declare_subscriber(key, to_agent)
    operator.declare_subscriber(key, to_operator)
    assert publish_until_received(sim, key, to_operator, "gt")
    time.sleep(0.3)
    assert to_agent.payloads == []


# --- requests: only the reasoner may act on the simulation -------------------------------

def test_only_the_reasoner_gets_sim_actions_served(connect):
    sim = Runtime(connect("sim"), ROBOT, "sim")
    served: list[str] = []

    def on_action(action: Action, env) -> ActionResult:
        served.append(env.source)
        return ActionResult(action.action_id, True, "done")

    sim.queryable(keys.sim_action(ROBOT), Action, on_action)
    reasoning = Runtime(connect("reasoning"), ROBOT, "reasoning")
    perception = Runtime(connect("perception"), ROBOT, "perception")
    operator = Runtime(connect("operator"), ROBOT, "operator")
    try:
        def reasoner_served() -> bool:
            try:
                reply = reasoning.request(keys.sim_action(ROBOT), Action("a1", "step"),
                                          ActionResult, timeout_s=1.0)
            except RequestError:
                return False
            return reply == ActionResult("a1", True, "done")

        assert wait_until(reasoner_served, timeout=10.0, period=0.1)
        for intruder in (perception, operator):
            with pytest.raises(RequestError, match="no reply"):
                intruder.request(keys.sim_action(ROBOT), Action("a2", "reset"), ActionResult,
                                 timeout_s=1.0)
        assert set(served) == {"reasoning/main"}, served
    finally:
        for rt in (sim, reasoning, perception, operator):
            rt.close()


@pytest.mark.parametrize("requester, key_name", [
    ("operator", "goals"), ("perception", "goals"),
    ("reasoning", "solve"), ("operator", "solve"), ("part_learning", "solve"),
    ("operator", "beliefs"), ("perception", "beliefs"),
    ("operator", "ground_truth_eval"), ("reasoning", "ground_truth_eval"),
    ("perception", "ground_truth_eval"),
])
def test_who_may_request_what(connect, requester, key_name):
    """Requests allowed exactly as docs/keyspace.md says (its owner serves each key)."""
    key = getattr(keys, key_name)(ROBOT)
    owner = keys.parse_data_key(key).service
    allowed = {"goals": {"operator"}, "solve": {"reasoning", "operator"},
               "beliefs": {"operator"}, "ground_truth_eval": {"operator"}}[key_name]
    server = Runtime(connect(owner), ROBOT, owner)
    # The ACL does not look at payload types: any request/reply pair shows the route.
    server.queryable(key, None, lambda _req, _env: ActionResult("r", True, owner))
    asker = Runtime(connect(requester), ROBOT, requester)
    # The operator may ask every one of these keys: its reply proves the server is reachable.
    witness = Runtime(connect("operator"), ROBOT, "operator")

    def served(rt: Runtime) -> bool:
        try:
            return rt.request(key, Action("q", "step"), ActionResult,
                              timeout_s=1.0) == ActionResult("r", True, owner)
        except RequestError:
            return False

    try:
        assert wait_until(lambda: served(witness), timeout=10.0, period=0.1)
        if requester in allowed:
            assert wait_until(lambda: served(asker), timeout=5.0, period=0.1)
        else:
            assert not served(asker)
    finally:
        for rt in (server, asker, witness):
            rt.close()


def test_a_service_cannot_serve_another_services_key(connect):
    """Perception declaring a queryable on the sim's action key never sees the reasoner's query."""
    fake = Runtime(connect("perception"), ROBOT, "perception")
    asked: list[str] = []
    fake.queryable(keys.sim_action(ROBOT), Action,
                   lambda a, env: asked.append(env.source) or ActionResult(a.action_id, True))
    reasoning = Runtime(connect("reasoning"), ROBOT, "reasoning")
    try:
        time.sleep(0.5)  # let the (refused) declaration reach the router
        with pytest.raises(RequestError, match="no reply"):
            reasoning.request(keys.sim_action(ROBOT), Action("a3", "step"), ActionResult,
                              timeout_s=1.0)
        assert asked == []
    finally:
        fake.close()
        reasoning.close()


# --- liveliness and status: each service speaks for itself only ------------------------

def test_supervisor_sees_tokens_and_status_but_not_impersonations(connect):
    sim = Runtime(connect("sim"), ROBOT, "sim")
    sim.start()  # liveliness token, status publisher and status queryable
    impostor = connect("perception")
    fake_token = impostor.liveliness().declare_token(keys.alive_key(ROBOT, "reasoning", "main"))
    supervisor = connect("supervisor")
    try:
        def tokens() -> set[str]:
            return {str(r.ok.key_expr) for r in supervisor.liveliness().get(
                keys.alive_pattern(ROBOT), timeout=1.0) if r.ok is not None}

        assert wait_until(lambda: keys.alive_key(ROBOT, "sim", "main") in tokens(), timeout=10.0)
        assert keys.alive_key(ROBOT, "reasoning", "main") not in tokens()

        def status_keys() -> set[str]:
            return {str(r.ok.key_expr) for r in supervisor.get(
                keys.status_pattern(ROBOT), timeout=1.0) if r.ok is not None}

        assert wait_until(lambda: keys.status(ROBOT, "sim", "main") in status_keys(), timeout=10.0)
    finally:
        fake_token.undeclare()
        sim.close()


# --- links: no valid certificate, no bus -------------------------------------------------

def test_client_certificate_from_another_ca_is_refused(router, certs, rogue_certs):
    """A "sim" certificate the attacker signed himself; he trusts the real router's CA."""
    with pytest.raises(zenoh.ZError):
        open_session(client_config(router, "sim", rogue_certs, trusted_ca=certs / "ca.pem"))


def test_router_certificate_from_another_ca_is_not_trusted(router, rogue_certs):
    """A client that trusts only another CA will not talk to this router (no man in the middle)."""
    with pytest.raises(zenoh.ZError):
        open_session(client_config(router, "sim", rogue_certs))


def test_tls_without_a_client_certificate_is_refused(router, certs):
    cfg = BusConfig(mode="client", connect=(router,), listen=(), overrides=(
        ("transport/link/tls/root_ca_certificate", _json(str(certs / "ca.pem"))),
        ("connect/timeout_ms", "3000"), ("connect/exit_on_failure", "true")))
    with pytest.raises(zenoh.ZError):
        open_session(cfg)


def test_plain_tcp_to_the_router_port_is_refused(router):
    port = router.rsplit(":", 1)[1]
    cfg = BusConfig(mode="client", connect=(f"tcp/127.0.0.1:{port}",), listen=(), overrides=(
        ("connect/timeout_ms", "3000"), ("connect/exit_on_failure", "true")))
    with pytest.raises(zenoh.ZError):
        open_session(cfg)


def test_unknown_identity_connects_but_may_do_nothing(connect):
    intruder, sim = connect("intruder"), connect("sim")
    got = Received()
    intruder.declare_subscriber(keys.frames(ROBOT), got)
    witness = connect("perception")
    seen = Received()
    witness.declare_subscriber(keys.frames(ROBOT), seen)
    assert publish_until_received(sim, keys.frames(ROBOT), seen, "sim")
    time.sleep(0.3)
    assert got.payloads == []
    assert [r for r in intruder.get(keys.status_pattern(ROBOT), timeout=1.0)] == []


# --- the shipped files agree with each other and with the service graph --------------------

CLIENT_IDENTITIES = ("sim", "perception", "reasoning", "part_learning", "pose_solver",
                     "supervisor", "operator")


def file_json(path: Path, key: str):
    return json.loads(zenoh.Config.from_file(str(path)).get_json(key))


def test_every_graph_service_has_a_secure_client_config_for_its_own_identity():
    from services.supervisor.core import load_graph
    graph_services = {s.name for s in load_graph(REPO / "deploy" / "graph.yml").services}
    assert graph_services <= set(CLIENT_IDENTITIES)
    for name in CLIENT_IDENTITIES:
        path = ZENOH_DIR / f"secure-client-{name}.json5"
        assert file_json(path, "mode") == "client", path
        assert file_json(path, "listen/endpoints") == [], path
        assert all(e.startswith("tls/") for e in file_json(path, "connect/endpoints")), path
        tls = file_json(path, "transport/link/tls")
        assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True, path
        assert Path(tls["connect_certificate"]).name == f"{name}.pem", path
        assert Path(tls["connect_private_key"]).name == f"{name}.key", path


def test_router_config_knows_every_identity_and_listens_on_tls_only():
    path = ZENOH_DIR / "secure-router.json5"
    assert all(e.startswith("tls/") for e in file_json(path, "listen/endpoints"))
    acl = file_json(path, "access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {name: [name] for name in (*CLIENT_IDENTITIES, "router")}
    rule_ids = {r["id"] for r in acl["rules"]}
    with_policy = {s for p in acl["policies"] for s in p["subjects"]}
    assert with_policy == set(subjects)
    assert {r for p in acl["policies"] for r in p["rules"]} == rule_ids  # no dead rules
    assert all(r["permission"] == "allow" for r in acl["rules"])


def test_service_command_line_with_the_shipped_client_config(connect, router, certs):
    """What a deployed service does: --zenoh-config secure-client-sim.json5 --connect ..."""
    import argparse

    from hanging.cli_args import add_bus_arguments, bus_config_from_args
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    tls = "transport/link/tls/"
    args = parser.parse_args([
        "--zenoh-config", str(ZENOH_DIR / "secure-client-sim.json5"), "--connect", router,
        "--cfg", f"{tls}root_ca_certificate:{_json(str(certs / 'ca.pem'))}",
        "--cfg", f"{tls}connect_certificate:{_json(str(certs / 'sim.pem'))}",
        "--cfg", f"{tls}connect_private_key:{_json(str(certs / 'sim.key'))}"])
    cfg = bus_config_from_args(args)
    got = Received()
    connect("perception").declare_subscriber(keys.frames(ROBOT), got)
    with open_session(cfg) as sim:
        assert publish_until_received(sim, keys.frames(ROBOT), got, "sim")


def test_secure_compose_overlay_covers_every_compose_service():
    import yaml
    base = yaml.safe_load((REPO / "deploy" / "compose.yml").read_text())["services"]
    secure = yaml.safe_load((REPO / "deploy" / "compose.secure.yml").read_text())["services"]
    assert set(secure) == set(base)
    for name, spec in secure.items():
        if name == "router":
            assert "deploy/zenoh/secure-router.json5" in spec["command"]
            continue
        env = spec["environment"]
        assert env["HANGING_ZENOH_CONFIG"] == f"deploy/zenoh/secure-client-{name}.json5"
        assert env["HANGING_ZENOH_CONNECT"].startswith("tls/")


# --- the embedded default bus stays on loopback -----------------------------------------

def test_embedded_default_binds_loopback_only():
    router = json.loads(zenoh_config(router_config()).get_json("listen/endpoints"))
    peer = json.loads(zenoh_config(BusConfig()).get_json("listen/endpoints"))
    endpoints = router + peer
    assert endpoints and all(e.startswith("tcp/127.0.0.1:") for e in endpoints), endpoints
    assert json.loads(zenoh_config(BusConfig()).get_json("scouting/multicast/enabled")) is False


def listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as in /proc/net/tcp*) of the TCP sockets listening on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:  # 0A = LISTEN
                found.add(address)
    return found


def admin_locators(session: zenoh.Session, mode: str) -> list[str]:
    reply = next(iter(session.get(f"@/{session.info.zid()}/{mode}", timeout=2.0)))
    return json.loads(reply.ok.payload.to_bytes())["locators"]


def test_running_default_router_and_peer_listen_on_loopback_only():
    """The embedded bus as run (router_config / BusConfig defaults) listens on 127.0.0.1 only."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # The admin space is switched on to look inside; listening is left as the defaults say.
    look = (("adminspace/enabled", "true"),)
    router = router_config(endpoint)
    peer = BusConfig(connect=(endpoint,))  # the services' default apart from the router port
    with open_session(replace(router, overrides=look)) as r_session, \
            open_session(replace(peer, overrides=look)) as p_session:
        assert admin_locators(r_session, "router") == [endpoint]
        peer_locators = admin_locators(p_session, "peer")
        assert peer_locators and all(loc.startswith("tcp/127.0.0.1:") for loc in peer_locators)
        assert listening_addresses(int(endpoint.rsplit(":", 1)[1])) == {"0100007F"}
