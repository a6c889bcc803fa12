"""The ``plant:`` section — what the simulated robot behind `robotd sim` and `robotd demo` is like —
and the wheel-kinematics options a CoroWare drive section carries (read here once, for the
``coroware_serial`` sink, its mock firmware and the hardware-like plant alike).

Two presets: ``ideal`` (the default of `robotd sim`: the exact unicycle, the pose known at every
tick, commands applied exactly) and ``hardware`` (the default of `robotd demo`: what the CoroBot
of the paper's lab is like, every number below with where it comes from in docs/hardware-path.md).
Any field overrides its preset.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from robotd.config.schema import ConfigError, Node


@dataclass(frozen=True)
class PlantParams:
    model: str = "ideal"
    quantise: bool = False  # the drive's integer ticks per PID period (the drive section's kinematics)
    baud: int = 0  # serial line: a command takes 10 bits/char at this rate (0: every tick, instantly)
    latency_s: float = 0.0  # command → wheels, on top of the line's transmission time
    lag_s: float = 0.0  # first-order actuator (wheel PID) time constant
    slip: float = 0.0  # fraction of the commanded turn rate lost to skid
    mocap_rate_hz: float = 0.0  # pose frames per second (0: the true pose at every tick)
    noise_m: float = 0.0  # σ of each position coordinate
    noise_deg: float = 0.0  # σ of heading
    spikes: bool = False  # Fig. 9 outliers: a start-up burst, then 0.5 % of frames
    seed: int | None = None  # None: sim.seed

    @property
    def ideal(self) -> bool:
        return self == replace(IDEAL, seed=self.seed)


IDEAL = PlantParams()
HARDWARE = PlantParams(model="hardware", quantise=True, baud=19200, latency_s=0.0, lag_s=0.15,
                       slip=0.3, mocap_rate_hz=100.0, noise_m=0.001, noise_deg=0.3, spikes=True)
PRESETS = {"ideal": IDEAL, "hardware": HARDWARE}


def parse_plant(n: Node, default: str = "ideal") -> PlantParams:
    """Read a ``plant:`` section over its preset (``model``, default ``default``)."""
    base = PRESETS[n.string("model", default, choices=tuple(PRESETS))]
    p = PlantParams(
        model=base.model,
        quantise=n.boolean("quantise", base.quantise),
        baud=n.integer("baud", base.baud, ge=0, le=4_000_000),  # the fastest UART rate Linux sets
        latency_s=n.number("latency_s", base.latency_s, ge=0, le=1),
        lag_s=n.number("lag_s", base.lag_s, ge=0, le=5),
        slip=n.number("slip", base.slip, ge=0, lt=1),
        mocap_rate_hz=n.number("mocap_rate_hz", base.mocap_rate_hz, ge=0, le=10000),
        noise_m=n.number("noise_m", base.noise_m, ge=0),
        noise_deg=n.number("noise_deg", base.noise_deg, ge=0),
        spikes=n.boolean("spikes", base.spikes),
        seed=n.integer("seed", 0, ge=0) if n.has("seed") else None,
    )
    if 0 < p.baud < 300:
        raise ConfigError(f"{n.path}.baud", f"expected 0 (no line) or at least 300, got {p.baud}")
    n.done()
    return p


def with_preset(raw: dict | None, preset: str) -> PlantParams:
    """The config's plant section read over another default preset (the demo's is ``hardware``)."""
    return parse_plant(Node(dict(raw or {}), "plant"), preset)


KINEMATICS_KEYS = ("wheel_diameter_m", "ticks_per_rev", "pid_period_s", "track_width_m", "track_multiplier",
                   "left_channel", "sign_1", "sign_2", "max_ticks")


def kinematics_options(opts: Node) -> dict:
    """The wheel-kinematics fields of a CoroWare drive section, checked (keyword arguments of
    ``robotd.plant.wheels.Kinematics``)."""
    k = {
        "wheel_diameter_m": opts.number("wheel_diameter_m", 0.1, gt=0),
        "ticks_per_rev": opts.integer("ticks_per_rev", 624, ge=1, le=1_000_000),
        "pid_period_s": opts.number("pid_period_s", 1.0 / 60.0, gt=0),
        "track_width_m": opts.number("track_width_m", 0.3, gt=0),
        "track_multiplier": opts.number("track_multiplier", 1.875, ge=1),
        "left_channel": opts.integer("left_channel", 1, ge=1, le=2),
        "sign_1": opts.integer("sign_1", 1, ge=-1, le=1),
        "sign_2": opts.integer("sign_2", -1, ge=-1, le=1),
        "max_ticks": opts.integer("max_ticks", 127, ge=1, le=32767),  # a mogo value is at most a 16-bit word
    }
    for name in ("sign_1", "sign_2"):
        if k[name] == 0:
            opts.problem(f"{opts.path}.{name}", "channel signs are +1 or −1, got 0")
    return k


def drive_kinematics_options(drive: dict) -> dict:
    """Kinematics of the config's drive when it is a CoroWare base, else the CoroBot defaults."""
    if drive.get("type") != "coroware_serial":
        return kinematics_options(Node({}, "drive"))
    return kinematics_options(Node({k: v for k, v in drive.items() if k in KINEMATICS_KEYS}, "drive"))


def drive_subtick(drive: dict) -> bool:
    """Whether the config's drive sends sub-tick commands (``coroware_serial``'s ``subtick``, default on);
    the hardware-like plant models the same drive."""
    if drive.get("type") != "coroware_serial":
        return True
    return Node({"subtick": drive.get("subtick", True)}, "drive").boolean("subtick")


# A serial board whose reply is late reads nothing else meanwhile: its wheels hold the last command
# for the whole stall (#24). The longest stall the last line plans for unless the drive section says
# otherwise (coroware_serial's stall_budget_s): the mock firmware's late reply, 0.3 s, and its wire time.
STALL_BUDGET_S = 0.35


def drive_stall_budget(drive: dict, plant: PlantParams) -> float:
    """The link stall (s) the last line budgets for the drive the plant models: none on the ideal
    plant (commands arrive every tick); the CoroWare drive's ``stall_budget_s`` on the hardware-like
    one, which is a CoroWare base whatever the config's drive (as its kinematics are)."""
    if plant.ideal:
        return 0.0
    if drive.get("type") != "coroware_serial":
        return STALL_BUDGET_S
    n = Node({k: drive[k] for k in ("stall_budget_s", "reply_timeout_s") if k in drive}, "drive")
    floor = n.number("reply_timeout_s", 0.0, gt=0) if n.has("reply_timeout_s") else 0.0
    return n.number("stall_budget_s", max(STALL_BUDGET_S, floor), ge=0, le=5)


__all__ = ["PlantParams", "IDEAL", "HARDWARE", "parse_plant", "with_preset", "kinematics_options",
           "drive_kinematics_options", "drive_subtick", "STALL_BUDGET_S", "drive_stall_budget"]
