"""stare.services.runtime's configuration: typed settings from defaults, a YAML file, the
environment and flags (`stare.services.runtime.config`), and the Zenoh config and
publisher QoS a config becomes (`stare.services.runtime.session`). No router needed.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass

import pytest
from zenoh_fixtures import free_port

from stare.schemas import keys
from stare.services.router import RouterConfig
from stare.services.runtime.config import (
    ENV_CONFIG,
    ConfigError,
    ServiceConfig,
    SessionConfig,
    config_or_exit,
    load_config,
    setting,
)


@dataclass(frozen=True, kw_only=True)
class DemoConfig(ServiceConfig):
    window: int = setting(10, "steps kept", min=1, max=100)
    gain: float = setting(0.5, "a gain", min=0.0, max=1.0)
    labels: tuple[str, ...] = setting(("a",), "labels")
    verbose: bool = setting(False, "more output")
    policy: str = setting("greedy", "policy", choices=("greedy", "random"))
    note: str | None = setting(None, "optional text")


def load(argv=(), env=None, **kw):
    return load_config(DemoConfig, list(argv), {} if env is None else env, **kw)


# --- configuration ----------------------------------------------------------------------


def test_defaults_and_mode_resolution():
    config = load()
    assert config == DemoConfig()
    # a service with no network flags joins the local router (stare router)
    assert config.session_mode == "client" and config.endpoints == ("tcp/127.0.0.1:7447",)
    assert config.instance is None and config.camera == "cam0"
    assert load(["--listen", "tcp/127.0.0.1:0"]).session_mode == "peer"
    assert load(["--connect", "tcp/127.0.0.1:7447"]).session_mode == "client"
    assert load(["--connect", "tcp/127.0.0.1:7447", "--mode", "peer"]).session_mode == "peer"


def test_flags_of_every_type():
    config = load(["--window", "5", "--gain", "0.25", "--labels", "x", "--labels", "y",
                   "--verbose", "--policy", "random", "--note", "hi", "--camera", "cam-2",
                   "--instance", "p1", "--listen", "tcp/127.0.0.1:0", "--scouting",
                   "--stats-interval", "0.5", "--log-level", "debug"])
    assert (config.window, config.gain, config.labels, config.verbose) == (5, 0.25, ("x", "y"),
                                                                           True)
    assert (config.policy, config.note, config.camera, config.instance) == ("random", "hi",
                                                                            "cam-2", "p1")
    assert config.listen == ("tcp/127.0.0.1:0",) and config.scouting
    assert config.stats_interval == 0.5 and config.log_level == "debug"
    assert load(["--no-verbose"]).verbose is False


def test_environment_variables():
    env = {"STARE_WINDOW": "7", "STARE_CONNECT": "tcp/127.0.0.1:1, tcp/127.0.0.1:2",
           "STARE_VERBOSE": "yes", "STARE_GAIN": "1", "STARE_NOTE": "", "PATH": "/bin"}
    config = load(env=env)
    assert config.window == 7 and config.verbose is True and config.gain == 1.0
    assert config.connect == ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2")
    assert config.note is None and config.session_mode == "client"


def test_yaml_file(tmp_path):
    path = tmp_path / "demo.yaml"
    path.write_text("window: 3\nstats-interval: 2\nconnect: [tcp/127.0.0.1:9]\n"
                    "labels: only\nnote: null\n")
    config = load(["--config", str(path)])
    assert config.window == 3 and config.stats_interval == 2.0
    assert config.connect == ("tcp/127.0.0.1:9",) and config.labels == ("only",)
    assert load(env={ENV_CONFIG: str(path)}).window == 3
    (tmp_path / "empty.yaml").write_text("")
    assert load(["--config", str(tmp_path / "empty.yaml")]) == DemoConfig()


def test_precedence_cli_over_env_over_file_over_default(tmp_path):
    path = tmp_path / "demo.yaml"
    path.write_text("window: 3\ngain: 0.1\npolicy: random\n")
    env = {"STARE_WINDOW": "7", "STARE_GAIN": "0.2"}
    config = load(["--config", str(path), "--window", "5"], env)
    assert (config.window, config.gain, config.policy, config.labels) == (5, 0.2, "random",
                                                                          ("a",))
    assert load(["--config", str(path)], env).window == 7
    assert load(["--config", str(path)]).window == 3
    # A list given on the command line replaces the one from the file, it does not extend it.
    path.write_text("connect: [tcp/127.0.0.1:1, tcp/127.0.0.1:2]\n")
    assert load(["--config", str(path), "--connect", "tcp/127.0.0.1:3"]).connect == (
        "tcp/127.0.0.1:3",)


def test_unknown_keys_are_errors_naming_the_key_and_the_valid_ones(tmp_path, caplog):
    path = tmp_path / "bad.yaml"
    path.write_text("window: 3\nwnidow: 4\n")
    with pytest.raises(ConfigError) as err:
        load(["--config", str(path)])
    text = str(err.value)
    assert "'wnidow'" in text and "window" in text and "stats_interval" in text
    assert str(path) in text
    with pytest.raises(ConfigError, match=r"unknown argument '--wnidow'.*--window"):
        load(["--wnidow", "3"])
    # Environment variables are shared between services: unknown ones are only logged.
    with caplog.at_level(logging.WARNING, logger="stare.services.runtime"):
        assert load(env={"STARE_WNIDOW": "3"}) == DemoConfig()
    assert "STARE_WNIDOW" in caplog.text and "STARE_WINDOW" in caplog.text


@pytest.mark.parametrize(("argv", "env", "yaml", "match"), [
    (["--window", "0"], {}, None, r"window \(from --window\) = 0 is out of range \[1, 100\]"),
    ([], {"STARE_GAIN": "2"}, None, r"gain \(from STARE_GAIN\) = 2.0 is out of range"),
    ([], {}, "stats_interval: 0\n", r"stats_interval \(from .*stats_interval\) = 0.0 is out"),
    (["--gain", "nan"], {}, None, r"gain \(from --gain\) must be finite"),
    ([], {"STARE_WINDOW": "abc"}, None, r"STARE_WINDOW: expected an integer, got 'abc'"),
    ([], {"STARE_VERBOSE": "maybe"}, None, r"STARE_VERBOSE: expected a boolean"),
    ([], {}, "window: x\n", r"window: expected an integer, got str 'x'"),
    ([], {}, "window: true\n", r"window: expected an integer, got bool"),
    ([], {}, "camera: 5\n", r"camera: expected a string \(quote it\)"),
    ([], {}, "window: null\n", r"window: may not be null"),
    ([], {}, "mode: bogus\n", r"mode .* = 'bogus' is not one of: client, peer, router"),
    (["--mode", "bogus"], {}, None, r"invalid choice: 'bogus'"),
    (["--camera", "a/b"], {}, None, r"camera \(from --camera\) = 'a/b' does not match"),
    ([], {"STARE_INSTANCE": "x" * 65}, None, r"instance .* does not match"),
    ([], {}, "- window\n", r"expected a mapping of settings, got list"),
    ([], {}, "window: [\n", r"not valid YAML"),
])
def test_bad_values_are_errors_naming_field_source_and_range(tmp_path, argv, env, yaml,
                                                             match):
    if yaml is not None:
        path = tmp_path / "c.yaml"
        path.write_text(yaml)
        argv = [*argv, "--config", str(path)]
    with pytest.raises(ConfigError, match=match):
        load(argv, env)


def test_missing_file_and_config_or_exit(tmp_path, capsys):
    with pytest.raises(ConfigError, match="cannot read config file"):
        load(["--config", str(tmp_path / "nope.yaml")])
    with pytest.raises(SystemExit) as stop:
        config_or_exit(DemoConfig, ["--window", "1000"], {}, prog="demo")
    assert stop.value.code == 2
    assert capsys.readouterr().err.startswith("demo: error: window (from --window)")
    with pytest.raises(SystemExit) as stop:
        load(["--help"])
    assert stop.value.code == 0 and "STARE_WINDOW" in capsys.readouterr().out


def test_fixed_fields_have_no_flag_env_or_key(tmp_path):
    assert load_config(RouterConfig, [], {}).session_mode == "router"
    with pytest.raises(ConfigError, match="unknown argument '--mode'"):
        load_config(RouterConfig, ["--mode", "client"], {})
    path = tmp_path / "r.yaml"
    path.write_text("mode: client\n")
    with pytest.raises(ConfigError, match=r"unknown key 'mode'"):
        load_config(RouterConfig, ["--config", str(path)], {})
    # A STARE_MODE meant for the services does not turn the router into a client.
    assert load_config(RouterConfig, [], {"STARE_MODE": "client"}).session_mode == "router"


# --- zenoh configuration ----------------------------------------------------------------


def _json(conf, key):
    return json.loads(conf.get_json(key))


def test_zenoh_config_defaults_are_loopback_and_no_discovery():
    from stare.services.runtime.session import zenoh_config

    conf = zenoh_config(ServiceConfig())  # no network flags: a client of the local router
    assert _json(conf, "mode") == "client" and _json(conf, "listen/endpoints") == []
    assert _json(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]

    conf = zenoh_config(ServiceConfig(mode="peer"))
    assert _json(conf, "mode") == "peer"
    assert _json(conf, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert _json(conf, "connect/endpoints") == []
    assert _json(conf, "scouting/multicast/enabled") is False
    assert _json(conf, "scouting/gossip/enabled") is False

    conf = zenoh_config(ServiceConfig(connect=("tcp/127.0.0.1:7447",), connect_timeout=2.5))
    assert _json(conf, "mode") == "client" and _json(conf, "listen/endpoints") == []
    assert _json(conf, "connect/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _json(conf, "connect/timeout_ms") == 2500

    conf = zenoh_config(ServiceConfig(scouting=True))
    assert _json(conf, "scouting/multicast/enabled") is True
    assert _json(conf, "scouting/gossip/enabled") is True

    conf = zenoh_config(RouterConfig())
    assert _json(conf, "mode") == "router"
    assert _json(conf, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _json(conf, "adminspace/permissions") == {"read": True, "write": False}


def test_the_wait_before_a_blocked_link_closes_stays_under_the_lease(tmp_path):
    """A frozen subscriber's blocked link must be closed before the router, held up by
    it, misses the other sessions' keep-alives (tests/test_chaos_pixels.py)."""
    from stare.services.runtime.session import zenoh_config

    wait = "transport/link/tx/queue/congestion_control/block/wait_before_close"
    assert _json(zenoh_config(ServiceConfig()), wait) == 5_000_000  # Zenoh's: 5 s of 10 s
    path = tmp_path / "lease.json5"
    path.write_text("{ transport: { link: { tx: { lease: 2000 } } } }")
    assert _json(zenoh_config(RouterConfig(zenoh_config=str(path))), wait) == 1_000_000
    # a client keeps its own: held up by its router, it must not close its link first
    assert _json(zenoh_config(ServiceConfig(zenoh_config=str(path))), wait) == 5_000_000
    path.write_text("{ transport: { link: { tx: { lease: 2000, queue: { congestion_control: "
                    "{ block: { wait_before_close: 300000 } } } } } } }")
    assert _json(zenoh_config(RouterConfig(zenoh_config=str(path))), wait) == 300_000


def test_zenoh_config_file_is_overridden_by_flags(tmp_path):
    from stare.services.runtime.session import zenoh_config

    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "router", transport: { unicast: { max_links: 2 } } }')
    conf = zenoh_config(ServiceConfig(zenoh_config=str(path), connect=("tcp/127.0.0.1:1",)))
    assert _json(conf, "mode") == "client"
    assert _json(conf, "transport/unicast/max_links") == 2


def test_publisher_qos_follows_the_table():
    import zenoh

    from stare.services.runtime.session import publisher_options

    frames = publisher_options(keys.frames("cam0"))
    assert frames["congestion_control"] == zenoh.CongestionControl.DROP
    assert frames["priority"] == zenoh.Priority.DATA
    assert frames["reliability"] == zenoh.Reliability.BEST_EFFORT
    attention = publisher_options(keys.attention("cam0"))
    assert attention["congestion_control"] == zenoh.CongestionControl.BLOCK
    assert attention["priority"] == zenoh.Priority.INTERACTIVE_HIGH
    assert attention["express"] is True
    assert attention["reliability"] == zenoh.Reliability.RELIABLE


def test_open_session_without_router_is_a_clear_error():
    from stare.services.runtime.session import SessionError, open_session

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with pytest.raises(SessionError, match=f"no Zenoh router reachable at {endpoint}"):
        open_session(SessionConfig(connect=(endpoint,), connect_timeout=0.1))



def test_the_fault_hook_variable_is_not_taken_for_an_unknown_setting():
    # runtime_config names the variable itself (it does not import runtime_loop): keep in step.
    from stare.services.runtime.config import _NOT_SETTINGS
    from stare.services.runtime.loop import FAULT_ENV

    assert FAULT_ENV in _NOT_SETTINGS


def test_the_start_up_line_shows_only_what_differs_from_the_defaults():
    from stare.services.attention import AttentionConfig
    from stare.services.runtime.config import describe

    config = AttentionConfig(connect=("tcp/127.0.0.1:1",), policy="random")
    assert describe(config) == "connect=('tcp/127.0.0.1:1',) policy='random'"
    assert describe(AttentionConfig()) == "all defaults"
    assert "stats_interval=5.0" in describe(config, everything=True)
