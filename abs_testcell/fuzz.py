"""Frame fuzzing of the wire contract and the controller, in closed loop with the emulator.

The plant and the controller run in lock-step in one process (as ``inproc``), and
every frame between them passes a mutator that, with a given probability, replaces
it by a hostile one:

- ``payload``: the right ID and DLC, random bytes (fails the CRC almost always);
- ``forged``: the right ID and DLC, random signal bytes with a *valid* E2E CRC and
  the next alive counter, i.e. any value a broken or malicious sender that knows the
  protection scheme could put there (reaches the supervisor and the control law);
- ``dlc``: the right ID, a wrong DLC (0 to 8 bytes);
- ``random_id``: a random 11-bit ID and DLC; ``extended``: a random 29-bit ID;
- ``remote``, ``error``: a remote frame, an error frame with random data;
- ``bitflip``: one to three bits of the frame flipped;
- ``replay``: a frame from up to 50 frames ago sent again; ``reorder``: this frame
  and the next swapped; ``drop``: the frame lost; ``duplicate``: sent twice.

Besides replacing frames (``p_mutate``), a plan can inject extra hostile frames
between the genuine ones (``inject``: a Poisson mean per frame), as a babbling or
malicious node on the same bus would.

Every frame the controller sends is then checked: its DLC, its E2E protection, each
signal within the DBC's minimum and maximum, and the safety property that matters
most: while the controller is in INIT or FAULT each valve command is PASSIVE. The
plant's command input is fuzzed the same way. An exception anywhere is a finding.

``run_episode`` is a pure function of its plan (the seed fixes every mutation), so a
failing plan found by hypothesis shrinks and replays exactly.
"""

from __future__ import annotations

import traceback
from collections import Counter, deque
from dataclasses import dataclass, field

import can
import numpy as np

from abs_common import config as cfgmod
from abs_common.dbc import Contract, load_contract
from abs_node.config import AbsConfig
from abs_node.node import AbsNode
from plant_node.config import PlantConfig
from plant_node.node import PlantNode

from .lockstep import ExchangeError, Lockstep

from .runner import resolved_configs

KINDS = (
    "payload",
    "forged",
    "dlc",
    "random_id",
    "extended",
    "remote",
    "error",
    "bitflip",
    "replay",
    "reorder",
    "drop",
    "duplicate",
)
SCENARIOS = ("fig5_dry_slip010", "wet_peak", "split_mu", "mu_jump_dry_to_wet")
NODE_TX = ("VALVE_CMD", "ABS_STATUS", "ABS_DIAG", "ABS_TIMING")


@dataclass(frozen=True)
class FuzzPlan:
    seed: int
    p_mutate: float = 0.05  # probability that a frame is mutated
    kinds: tuple[str, ...] = KINDS
    scenario: str = "fig5_dry_slip010"
    max_frames: int = 20_000  # frames into the controller (both directions counted)
    fuzz_commands: bool = True  # also mutate the controller's frames on their way to the plant
    inject: float = 0.0  # mean number of extra hostile frames injected after each frame (Poisson)


@dataclass
class FuzzResult:
    frames: int = 0  # frames delivered to a parser (plant or controller)
    mutated: int = 0
    by_kind: Counter = field(default_factory=Counter)
    steps: int = 0
    commands_checked: int = 0
    frames_checked: int = 0
    out_of_limits: list[str] = field(default_factory=list)
    unsafe_commands: list[str] = field(default_factory=list)
    exceptions: list[str] = field(default_factory=list)
    faults: Counter = field(default_factory=Counter)
    states: Counter = field(default_factory=Counter)

    def merge(self, o: FuzzResult) -> None:
        self.frames += o.frames
        self.mutated += o.mutated
        self.by_kind.update(o.by_kind)
        self.steps += o.steps
        self.commands_checked += o.commands_checked
        self.frames_checked += o.frames_checked
        self.out_of_limits += o.out_of_limits
        self.unsafe_commands += o.unsafe_commands
        self.exceptions += o.exceptions
        self.faults.update(o.faults)
        self.states.update(o.states)

    @property
    def findings(self) -> int:
        return len(self.out_of_limits) + len(self.unsafe_commands) + len(self.exceptions)


class Mutator:
    """Turns one frame into zero, one or two frames (seeded, reproducible)."""

    def __init__(self, contract: Contract, e2e, plan: FuzzPlan, rng: np.random.Generator) -> None:  # noqa: ANN001
        self.c = contract
        self.e2e = e2e
        self.plan = plan
        self.rng = rng
        self.history: deque[can.Message] = deque(maxlen=50)
        self.held: can.Message | None = None
        self.counters: dict[int, int] = {}
        self.ids = sorted(contract.by_id)
        self.by_kind: Counter = Counter()

    def __call__(self, msg: can.Message) -> list[can.Message]:
        r = self.rng
        out: list[can.Message]
        if msg.arbitration_id in self.c.by_id and not msg.is_error_frame and len(msg.data) >= 2:
            self.counters[msg.arbitration_id] = msg.data[1] & 0x0F
        if r.random() >= self.plan.p_mutate:
            out = [msg]
        else:
            kind = self.plan.kinds[int(r.integers(len(self.plan.kinds)))]
            self.by_kind[kind] += 1
            out = self._mutate(kind, msg)
        self.history.append(msg)
        if self.plan.inject > 0.0:
            for _ in range(int(r.poisson(self.plan.inject))):
                kind = self.plan.kinds[int(r.integers(len(self.plan.kinds)))]
                if kind in ("drop", "reorder"):  # nothing to inject: send a random frame instead
                    kind = "random_id"
                self.by_kind[kind] += 1
                src = self.history[int(r.integers(len(self.history)))]
                out += [x for x in self._mutate(kind, src) if x is not src or kind in ("replay", "duplicate")]
        if self.held is not None:  # a reordered frame goes out after the next one
            out.append(self.held)
            self.held = None
        return out

    def _frame(self, arb: int, data: bytes, **kw) -> can.Message:  # noqa: ANN003
        return can.Message(arbitration_id=arb, data=data, dlc=len(data), is_extended_id=kw.pop("ext", False), **kw)

    def _mutate(self, kind: str, msg: can.Message) -> list[can.Message]:
        r = self.rng
        arb, dlc = msg.arbitration_id, len(msg.data)
        if kind == "payload":
            return [self._frame(arb, r.bytes(dlc))]
        if kind == "forged":
            spec = self.c.by_id.get(arb)
            if spec is None or spec.dlc < 2:
                return [msg]
            buf = bytearray(r.bytes(spec.dlc))
            buf[1] = (buf[1] & 0xF0) | ((self.counters.get(arb, 0) + 1) & 0x0F)
            self.e2e.protect(buf, spec.data_ids)
            return [self._frame(arb, bytes(buf))]
        if kind == "dlc":
            n = int(r.integers(0, 9))
            if n == dlc:
                n = (n + 1) % 9
            return [self._frame(arb, r.bytes(n))]
        if kind == "random_id":
            return [self._frame(int(r.integers(0, 0x800)), r.bytes(int(r.integers(0, 9))))]
        if kind == "extended":
            return [self._frame(int(r.integers(0, 0x20000000)), r.bytes(int(r.integers(0, 9))), ext=True)]
        if kind == "remote":
            return [can.Message(arbitration_id=arb, is_remote_frame=True, dlc=int(r.integers(0, 9)), is_extended_id=False)]
        if kind == "error":
            return [can.Message(arbitration_id=int(r.integers(0, 0x20000000)), is_error_frame=True, data=r.bytes(8), is_extended_id=False)]
        if kind == "bitflip":
            buf = bytearray(msg.data)
            if not buf:
                return [msg]
            for _ in range(int(r.integers(1, 4))):
                b = int(r.integers(0, len(buf) * 8))
                buf[b // 8] ^= 1 << (b % 8)
            return [self._frame(arb, bytes(buf))]
        if kind == "replay":
            if not self.history:
                return [msg]
            old = self.history[int(r.integers(len(self.history)))]
            return [msg, old]
        if kind == "reorder":
            self.held = msg
            return []
        if kind == "drop":
            return []
        if kind == "duplicate":
            return [msg, msg]
        raise ValueError(kind)


class Checker:
    """Every frame the controller sends: DLC, E2E, DBC limits, passive in INIT/FAULT."""

    def __init__(self, contract: Contract, e2e) -> None:  # noqa: ANN001
        self.c = contract
        self.e2e = e2e
        self.specs = {contract.message(n).frame_id: contract.message(n) for n in NODE_TX}
        self.cmd_id = contract.message("VALVE_CMD").frame_id

    def check(self, m: can.Message, sup_state: str, res: FuzzResult) -> None:
        spec = self.specs.get(m.arbitration_id)
        res.frames_checked += 1
        where = f"{sup_state} frame 0x{m.arbitration_id:03X} {bytes(m.data).hex()}"
        if spec is None:
            res.out_of_limits.append(f"unexpected ID: {where}")
            return
        if len(m.data) != spec.dlc or not self.e2e.check(m.data, spec.data_ids):
            res.out_of_limits.append(f"DLC or E2E wrong: {where}")
            return
        vals = spec.cantools_message.decode(m.data, decode_choices=False, scaling=True)
        for name, s in spec.signals.items():
            v = vals.get(name)
            if v is None:
                continue
            if not (s.minimum - 1e-9 <= float(v) <= s.maximum + 1e-9) or (s.choices and int(v) not in s.choices):
                res.out_of_limits.append(f"{spec.name}.{name} = {v} outside [{s.minimum}, {s.maximum}]: {where}")
        if m.arbitration_id == self.cmd_id:
            res.commands_checked += 1
            if sup_state in ("INIT", "FAULT") and (vals["Mode_F"] or vals["Mode_R"]):
                res.unsafe_commands.append(f"active valve command in {sup_state}: {where}")


def _build(plan: FuzzPlan) -> tuple[PlantNode, AbsNode, Contract]:
    scenario, spath, plant_raw, abs_raw = resolved_configs(plan.scenario, None, None, None)
    abs_raw["clock"] = "sim"
    plant_cfg = cfgmod.build(PlantConfig, plant_raw, f"{spath}: plant")
    abs_cfg = cfgmod.build(AbsConfig, abs_raw, f"{spath}: controller")
    contract = load_contract(plant_cfg.dbc)
    return PlantNode(plant_cfg, scenario, lockstep=True, contract=contract), AbsNode(abs_cfg, contract), contract


def _exc(where: str, e: BaseException) -> str:
    tb = traceback.extract_tb(e.__traceback__)[-1]
    return f"{where}: {type(e).__name__}: {e} ({tb.filename}:{tb.lineno})"


def run_episode(plan: FuzzPlan) -> FuzzResult:
    """One closed-loop stop with mutated frames in both directions; never raises."""
    res = FuzzResult()
    rng = np.random.default_rng(plan.seed)
    plant, node, contract = _build(plan)
    mut_in = Mutator(contract, node.e2e, plan, rng)
    mut_out = Mutator(contract, node.e2e, plan, rng)
    check = Checker(contract, node.e2e)

    def to_plant(answer: list[can.Message]) -> list[can.Message]:
        for a in answer:
            check.check(a, node.sup.state, res)
        return [m for a in answer for m in (mut_out(a) if plan.fuzz_commands else [a])]

    ex = Lockstep(plant, node, to_node=mut_in, to_plant=to_plant)
    while ex.frames < plan.max_frames:
        try:
            more = ex.cycle()
        except ExchangeError as e:  # a finding, recorded
            res.exceptions.append(_exc(e.where, e.__cause__ or e))
            break
        res.states[node.sup.state] += 1
        if not more:
            break
    res.frames, res.steps = ex.frames, ex.steps
    return _finish(res, node, mut_in, mut_out)


def _finish(res: FuzzResult, node: AbsNode, *muts: Mutator) -> FuzzResult:
    for m in muts:
        res.by_kind.update(m.by_kind)
    res.mutated = sum(res.by_kind.values())
    if node.sup.fault != "NONE":
        res.faults[node.sup.fault] += 1
    return res


def plans(max_frames: int):  # noqa: ANN201 - a hypothesis strategy (hypothesis: the test extra)
    """Hypothesis strategy over fuzz plans: seed, mutation rate (log-uniform 1e-4..0.2, so
    that some stops stay under ABS control and others are flooded), the kinds mixed,
    the scenario, and whether the command direction is fuzzed too."""
    from hypothesis import strategies as st

    return st.builds(
        FuzzPlan,
        seed=st.integers(0, 2**32 - 1),
        p_mutate=st.floats(-4.0, np.log10(0.2)).map(lambda e: float(10.0**e)),
        kinds=st.lists(st.sampled_from(KINDS), min_size=1, unique=True).map(tuple),
        scenario=st.sampled_from(SCENARIOS),
        max_frames=st.just(max_frames),
        fuzz_commands=st.booleans(),
        inject=st.sampled_from([0.0, 0.0, 0.5, 2.0, 8.0, 20.0]),
    )


def check_plan(plan: FuzzPlan, total: FuzzResult | None = None) -> FuzzResult:
    """The property: no exception, no frame outside its limits, no active command in INIT/FAULT."""
    res = run_episode(plan)
    if total is not None:
        total.merge(res)
    assert not res.exceptions, res.exceptions[:3]
    assert not res.out_of_limits, res.out_of_limits[:3]
    assert not res.unsafe_commands, res.unsafe_commands[:3]
    return res
