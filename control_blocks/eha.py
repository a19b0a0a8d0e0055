"""Control of an electro-hydrostatic actuator (Paper D sec. 4.3, thesis sec. 3.4).

``EhaSpeedCommand``: the servo drive's speed reference from velocity feedforward, position
feedback and high-passed load-pressure feedback, Eq. 6-9 (Eq. 3.52-3.55).
``LoadHoldingLogic``: when the load-holding poppet valves open, Eq. 10 (Eq. 3.56).
"""

from __future__ import annotations

import math

from control_blocks.base import Block, Param

_GAIN = (0.0, 1e4)
PA_PER_BAR = 1.0e5


class EhaSpeedCommand(Block):
    """omega_ref = k_w (kp e + v_ref - u_PF): Paper D Eq. 6 (thesis Eq. 3.52), with
    k_w = Aa / D for dp_L > 0, Ab / D otherwise (Eq. 7 / 3.53), the pressure feedback
    u_PF = kpf s / (s + wpf) dp_L (Eq. 8 / 3.54) and dp_L = p_A - (Ab / Aa) p_B (Eq. 9 / 3.55).

    The high-pass is discretised by backward Euler: y_k = (y_{k-1} + kpf (dp_k - dp_{k-1}))
    / (1 + wpf Ts). Inputs: the position reference and its rate, the measured stroke, both
    chamber pressures (Pa), and the load-holding signal ``lh``: while the poppets are told to
    stay shut (lh < 0.5) the speed reference is 0 (assumption: the seed is silent; a pump run
    against shut poppets only heats the oil at the relief valve). Outputs: ``u``, the speed
    reference as a share of the drive's maximum speed (the set-point the drive is sent, -1..1),
    ``omega_ref`` (rad/s, unlimited) and ``dp_load`` (Pa).
    """

    inputs = ("x_ref", "v_ref", "x", "p_a", "p_b", "lh")
    outputs = ("u", "omega_ref", "dp_load")
    parameters = (
        Param("kp", *_GAIN, tunable=True),
        Param("kpf", 0.0, 1.0, tunable=True),  # m/(bar s)
        Param("wpf", 0.0, 1e4, lo_open=True),  # rad/s
        Param("piston_diameter", 0.0, 1.0, lo_open=True),  # m
        Param("rod_diameter", 0.0, 1.0, lo_open=True),  # m
        Param("displacement_cc", 0.0, 1e4, lo_open=True),  # cm^3/rev
        Param("max_speed_rpm", 0.0, 1e5, lo_open=True),
    )

    def __init__(
        self,
        ts: float,
        kp: float,
        kpf: float,
        wpf: float,
        piston_diameter: float,
        rod_diameter: float,
        displacement_cc: float,
        max_speed_rpm: float,
    ) -> None:
        self.ts = ts
        self.kp = self.check("kp", kp)
        self.kpf = self.check("kpf", kpf)
        self.wpf = self.check("wpf", wpf)
        d = self.check("piston_diameter", piston_diameter)
        r = self.check("rod_diameter", rod_diameter)
        if r >= d:
            raise ValueError(f"rod_diameter {r:g} m must be below piston_diameter {d:g} m")
        self.piston_diameter, self.rod_diameter = d, r
        self.displacement_cc = self.check("displacement_cc", displacement_cc)
        self.max_speed_rpm = self.check("max_speed_rpm", max_speed_rpm)
        self.area_a = math.pi / 4.0 * d * d
        self.area_b = self.area_a - math.pi / 4.0 * r * r
        disp = displacement_cc * 1e-6 / (2.0 * math.pi)  # m^3/rad
        self._kw_a = self.area_a / disp
        self._kw_b = self.area_b / disp
        self._w_max = max_speed_rpm * 2.0 * math.pi / 60.0
        self._ratio = self.area_b / self.area_a
        self._out = [0.0, 0.0, 0.0]
        self.reset()

    def reset(self) -> None:
        self._pf = 0.0
        self._dp_prev = 0.0
        self._started = False

    def get_state(self) -> tuple[float, float, bool]:
        # plain floats: the inputs may be numpy scalars, and a snapshot must equal its restore
        return (float(self._pf), float(self._dp_prev), self._started)

    def set_state(self, state) -> None:
        self._pf, self._dp_prev, self._started = float(state[0]), float(state[1]), bool(state[2])

    def step(
        self, x_ref: float, v_ref: float, x: float, p_a: float, p_b: float, lh: float
    ) -> list[float]:
        dp = p_a - self._ratio * p_b  # Eq. 9
        dp_bar = dp / PA_PER_BAR
        if not self._started:  # the filter starts at rest on the first pressure it sees
            self._dp_prev = dp_bar
            self._started = True
        self._pf = (self._pf + self.kpf * (dp_bar - self._dp_prev)) / (1.0 + self.wpf * self.ts)
        self._dp_prev = dp_bar
        kw = self._kw_a if dp > 0.0 else self._kw_b  # Eq. 7
        w = kw * (self.kp * (x_ref - x) + v_ref - self._pf) if lh >= 0.5 else 0.0  # Eq. 6
        u = w / self._w_max
        self._out[0] = 1.0 if u > 1.0 else (-1.0 if u < -1.0 else u)
        self._out[1] = w
        self._out[2] = dp
        return self._out


class LoadHoldingLogic(Block):
    """u_LH = 1 when |e_c| > 0.1 mm or |v_ref| > 0, else 0: Paper D Eq. 10 (thesis Eq. 3.56).

    ``e_open`` is the seed's 0.1 mm; ``hold_s`` keeps the poppets open that long after the
    condition last held (0, the default, is the seed's rule exactly; assumption where set: a
    short hold stops the poppets chattering on sensor noise at the threshold). Outputs ``lh``
    (1 open, 0 shut).
    """

    inputs = ("x_ref", "x", "v_ref")
    outputs = ("lh",)
    parameters = (
        Param("e_open", 0.0, 0.1, lo_open=True, tunable=True),
        Param("hold_s", 0.0, 10.0, tunable=True),
    )

    def __init__(self, ts: float, e_open: float = 1e-4, hold_s: float = 0.0) -> None:
        self.ts = ts
        self.e_open = self.check("e_open", e_open)
        self.hold_s = self.check("hold_s", hold_s)
        self.reset()

    def reset(self) -> None:
        self._since = math.inf  # time since the open condition last held

    def get_state(self) -> tuple[float]:
        return (self._since,)

    def set_state(self, state) -> None:
        self._since = float(state[0])

    def step(self, x_ref: float, x: float, v_ref: float) -> float:
        if abs(x_ref - x) > self.e_open or v_ref != 0.0:
            self._since = 0.0
        else:
            self._since += self.ts
        return 1.0 if self._since <= self.hold_s else 0.0
