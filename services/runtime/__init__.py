"""What every service process shares: typed config, Zenoh sessions, the service loop and
access control. A service shell imports `stare.services.runtime.shell`.

Modules: `shell` (`Service`, `run_service`, `run_program`, logging: the entry points),
`service` (the `Service` class), `messaging` (its subscriptions and publishing),
`telemetry` (its heartbeats, stats and accounting),
`accounting` (sequence numbers and what each consumer missed), `config` (settings from
defaults, YAML, environment and flags; the dataclasses are in `settings`, the per-field
readers in `fields`), `session` (opening sessions, publisher QoS),
`loop` (bounded inboxes, latency, log limits), `parts` (subscriptions, timers),
`security` (access control: parsing the ``security:`` section; what it is and its Zenoh
side in `access`, reading secrets in `secret_files`).

Imports nothing itself, so reading a config (`config`) does not load zenoh.
"""
