"""A plain-numpy reference of the per-cycle equations that ``Network.step`` runs (no growth).

:class:`NumpyReference` copies a :class:`growsnn_torch.Network`'s compiled topology
(``net.topology()``) and state into numpy arrays and then runs, each cycle, exactly the math
of ``growsnn_torch.cycle.propagate``, ``growsnn_torch.cycle.learn`` and the cheap threshold
tests that decide when ``Network.structural_checks`` runs:

- input neurons: Eq. 5 with subtractive reset (``dynamics.integrate_and_fire_input``);
- per non-input layer, in feed-forward order: Eq. 2 (dendrite input, a weighted bincount),
  Eq. 3 (sigmoid), Eq. 4 (dendrite sum minus inhibition), Eq. 5 (fire and reset to 0);
- activity traces of neurons and dendrites;
- ρ = gain · reward (Eq. 6 is linear; the gain is the library's compiled ``reward_gain``),
  the φ_i mapping, Eq. 7 and Eq. 9 (clipped to [0, 1]), Eq. 8 (clipped, then normalised per
  neuron) and Eq. 10;
- the per-cycle growth/pruning tests (weak weights, reward potentials over θ_R, class-axon
  clock). Their outcome is returned, never acted on: the reference has a fixed structure.

It is the baseline of ``bench/run.py`` (our cycle as a ratio to plain numpy) and a check
that the library computes what the equations say (:func:`check_agreement`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from growsnn_torch import Network, NetworkConfig

F32 = np.float32


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().numpy().copy()


@dataclasses.dataclass
class _Layer:
    neurons: np.ndarray
    exc_axons: np.ndarray
    exc_source: np.ndarray
    exc_dendrite_local: np.ndarray
    dendrites: np.ndarray
    dendrite_owner_local: np.ndarray
    inh_axons: np.ndarray
    inh_source: np.ndarray
    inh_target_local: np.ndarray
    n_dendrites: int
    n_neurons: int


class NumpyReference:
    """The per-cycle math of ``Network.step`` on numpy arrays, for a frozen structure."""

    def __init__(self, net: Network) -> None:
        c: NetworkConfig = net.config
        self.c = c
        topo = net.topology()
        nt, dt, at = net.neurons, net.dendrites, net.axons
        n, d, a = nt.n, dt.n, at.n
        self.n = n
        self.n_inputs = c.n_inputs
        self.out_rows = slice(c.n_inputs, c.n_inputs + c.n_outputs)
        # neuron state
        self.potential = _np(nt.potential[:n]).astype(F32)
        self.spike = _np(nt.spike[:n]).astype(F32)
        self.activity = _np(nt.activity[:n]).astype(F32)
        self.reward_potential = _np(nt.reward_potential[:n]).astype(F32)
        self.rho = np.zeros(n, F32)
        self.decay = _np(nt.decay[:n]).astype(F32)
        self.threshold = _np(nt.threshold[:n]).astype(F32)
        # dendrite and axon state
        self.d_output = _np(dt.output[:d]).astype(F32)
        self.d_activity = _np(dt.activity[:d]).astype(F32)
        self.d_weight = _np(dt.weight[:d]).astype(F32)
        self.a_weight = _np(at.weight[:a]).astype(F32)
        self.a_eligibility = _np(at.eligibility[:a]).astype(F32)
        self.d_eligibility = _np(dt.eligibility[:d]).astype(F32)
        self.reward_baseline = float(net.reward_baseline)
        self.cycle = int(net.cycle)
        self.next_class_axon_cycle = int(net.next_class_axon_cycle)
        # compiled topology
        self.layers = [
            _Layer(
                neurons=_np(li.neurons),
                exc_axons=_np(li.exc_axons),
                exc_source=_np(li.exc_source),
                exc_dendrite_local=_np(li.exc_dendrite_local),
                dendrites=_np(li.dendrites),
                dendrite_owner_local=_np(li.dendrite_owner_local),
                inh_axons=_np(li.inh_axons),
                inh_source=_np(li.inh_source),
                inh_target_local=_np(li.inh_target_local),
                n_dendrites=int(li.dendrites.numel()),
                n_neurons=int(li.neurons.numel()),
            )
            for li in topo.layers
        ]
        self.exc_axons = _np(topo.exc_axons)
        self.exc_source = _np(topo.exc_source)
        self.exc_post = _np(topo.exc_post)
        self.inh_axons = _np(topo.learned_inh_axons)
        self.inh_source = _np(topo.learned_inh_source)
        self.inh_post = _np(topo.learned_inh_post)
        self.dendrites = _np(topo.dendrites)
        self.dendrite_owner = _np(topo.dendrite_owner)
        self.non_input = _np(topo.non_input_neurons)
        self.gain = _np(topo.reward_gain).astype(F32)
        self.owner_count = int(topo.owner_count)
        counts = np.bincount(self.dendrite_owner, minlength=self.owner_count)
        self.equal_share = (1.0 / np.maximum(counts, 1)).astype(F32)[self.dendrite_owner]

    # ------------------------------------------------------------------ one cycle
    def step(self, current: np.ndarray, reward: float) -> np.ndarray:
        """One cycle; returns the output spikes (a view). Structural tests are in
        :attr:`last_checks` (``(prune_due, growth_due, class_axon_due)``)."""
        self._propagate(np.asarray(current, F32))
        self._learn(float(reward))
        self.last_checks = self._structural_checks()
        self.cycle += 1
        return self.spike[self.out_rows]

    def _propagate(self, current: np.ndarray) -> None:
        c = self.c
        spike, potential = self.spike, self.potential
        k = self.n_inputs
        # Eq. 5 for inputs, subtractive reset with the remainder capped below θ
        th = self.threshold[:k]
        p = potential[:k] * self.decay[:k] + current
        fired = p >= th
        potential[:k] = np.where(fired, np.minimum(p - th, th * F32(0.999999)), p)
        spike[:k] = fired
        steep, dthr = F32(c.dendrite_steepness), F32(c.dendrite_threshold)
        for li in self.layers:
            # Eq. 2: I_d = Σ O_a+ w_a+
            i_d = np.bincount(
                li.exc_dendrite_local,
                weights=spike[li.exc_source] * self.a_weight[li.exc_axons],
                minlength=li.n_dendrites,
            ).astype(F32)
            # Eq. 3
            o_d = F32(1.0) / (F32(1.0) + np.exp(-(i_d - dthr) * steep))
            self.d_output[li.dendrites] = o_d
            # Eq. 4: I_j = Σ O_d w_d − Σ O_a- w_a-
            i_j = np.bincount(
                li.dendrite_owner_local,
                weights=o_d * self.d_weight[li.dendrites],
                minlength=li.n_neurons,
            )
            i_j -= np.bincount(
                li.inh_target_local,
                weights=spike[li.inh_source] * self.a_weight[li.inh_axons],
                minlength=li.n_neurons,
            )
            # Eq. 5: fire at θ, reset to rest
            rows = li.neurons
            p = potential[rows] * self.decay[rows] + i_j.astype(F32)
            fired = p >= self.threshold[rows]
            p[fired] = 0.0
            potential[rows] = p
            spike[rows] = fired
        ad = F32(c.activity_decay)
        self.activity *= ad
        self.activity += spike * (F32(1.0) - ad)
        self.d_activity *= ad
        self.d_activity += self.d_output * (F32(1.0) - ad)

    def _learn(self, reward: float) -> None:
        c = self.c
        learning_reward = reward
        if c.reward_baseline_decay > 0.0:
            learning_reward = min(1.0, max(-1.0, reward - self.reward_baseline))
            dec = c.reward_baseline_decay
            self.reward_baseline = dec * self.reward_baseline + (1.0 - dec) * reward
        rho = self.rho
        np.multiply(self.gain, F32(learning_reward), out=rho)
        growth_reward = (
            reward
            if c.reward_baseline_decay > 0.0 and not c.baseline_for_growth
            else learning_reward
        )
        act = self.activity
        pivot = F32(c.activity_pivot)
        low = act / pivot - F32(1.0)
        if c.phi_i_silent != -1.0:
            low = low * F32(-c.phi_i_silent)
        phi = np.where(act < pivot, low, (act - pivot) / (F32(1.0) - pivot))
        eta_a, eta_d = F32(c.eta_a), F32(c.eta_d)
        delayed = c.punishment_trace_decay > 0.0
        punished = delayed and learning_reward <= c.punishment_level
        lam, gain = F32(c.punishment_trace_decay), F32(c.punishment_trace_gain)

        def product(pre: np.ndarray, post_act: np.ndarray, trace: np.ndarray, rows) -> np.ndarray:
            # pre · φ_j, or in a punished cycle g_p · e with e ← λ_p e + pre · φ_j (deviation)
            x = pre * post_act
            if not delayed:
                return x
            e = trace[rows] * lam + x
            trace[rows] = e
            return e * gain if punished else x

        w = self.a_weight
        # Eq. 7
        post = self.exc_post
        x = product(phi[self.exc_source], act[post], self.a_eligibility, self.exc_axons)
        dw = rho[post] * eta_a * x
        w[self.exc_axons] = np.clip(w[self.exc_axons] + dw, 0.0, 1.0)
        # Eq. 9 (no change while φ_i < 0)
        post = self.inh_post
        pre = phi[self.inh_source]
        x = product(pre, act[post], self.a_eligibility, self.inh_axons)
        dw = rho[post] * -eta_a * x
        dw[pre < 0] = 0.0
        w[self.inh_axons] = np.clip(w[self.inh_axons] + dw, 0.0, 1.0)
        # Eq. 8, then normalised per owner
        owner = self.dendrite_owner
        dens = self.dendrites
        x = product(self.d_activity[dens], act[owner], self.d_eligibility, dens)
        wd = self.d_weight[dens] + rho[owner] * eta_d * x
        np.clip(wd, 0.0, 1.0, out=wd)
        total = np.bincount(owner, weights=wd, minlength=self.owner_count).astype(F32)[owner]
        pos = total > 0
        self.d_weight[dens] = np.where(pos, wd / np.maximum(total, F32(1e-12)), self.equal_share)
        # Eq. 10
        rows = self.non_input
        self.reward_potential[rows] = self.reward_potential[rows] * F32(
            c.reward_potential_decay
        ) + act[rows] * (self.gain[rows] * F32(growth_reward))

    def _structural_checks(self) -> tuple[bool, bool, bool]:
        c = self.c
        w = self.a_weight
        prune_due = bool(
            (w[self.exc_axons] < c.prune_threshold).any()
            or (w[self.inh_axons] < c.prune_threshold).any()
            or (self.d_weight[self.dendrites] < c.dendrite_prune_threshold).any()
        )
        r = self.reward_potential[self.non_input]
        growth_due = bool(((r >= c.theta_R_positive) | (r <= -c.theta_R_negative)).any())
        class_due = self.cycle >= self.next_class_axon_cycle
        return prune_due, growth_due, class_due


# ---------------------------------------------------------------------- building and checking
def frozen_config(config: NetworkConfig) -> NetworkConfig:
    """``config`` with growth and pruning switched off (the structure stays as it is)."""
    return dataclasses.replace(
        config,
        class_axon_rate=0.0,
        theta_R_positive=1e30,
        theta_R_negative=1e30,
        prune_threshold=0.0,
        dendrite_prune_threshold=0.0,
    )


def freeze(net: Network) -> Network:
    """Switch growth and pruning off on a built network, in place (returns it)."""
    net.config = frozen_config(net.config)
    net.next_class_axon_cycle = 2**62
    return net


def grow_network(
    seed: int = 0,
    target_neurons: int = 40,
    target_axons: int = 300,
    max_cycles: int = 20000,
    config: NetworkConfig | None = None,
) -> Network:
    """Grow a network from random input currents and rewards until it has about
    ``target_neurons`` neurons or ``target_axons`` axons, then freeze its structure."""
    # a low θ_R grows faster than the paper's; the default class-axon rate keeps axons ~7/neuron
    cfg = config or NetworkConfig(theta_R_positive=2.0, theta_R_negative=2.0)
    net = Network.initial(cfg, seed=seed)
    gen = torch.Generator().manual_seed(seed + 1)
    currents = torch.rand(max_cycles, cfg.n_inputs, generator=gen)
    rewards = (torch.rand(max_cycles, generator=gen) * 2 - 1).tolist()
    for t in range(max_cycles):
        net.step(currents[t], rewards[t])
        if t % 25 == 0:
            s = net.summary()
            if s.neurons >= target_neurons or s.excitatory_axons + s.inhibitory_axons >= (
                target_axons
            ):
                break
    return freeze(net)


def check_agreement(net: Network, cycles: int = 300, seed: int = 0) -> dict[str, float]:
    """Run a frozen ``net`` and its numpy reference side by side on the same random inputs.

    Raises AssertionError if any spike differs or a weight differs by more than 1e-5.
    Returns ``{"cycles", "spikes", "max_axon_weight_diff", "max_dendrite_weight_diff"}``.
    ``net`` is stepped (it is changed).
    """
    if net.config.class_axon_rate > 0 or net.next_class_axon_cycle < 2**60:
        freeze(net)
    net.topology()
    ref = NumpyReference(net)
    rng = np.random.default_rng(seed)
    currents = rng.random((cycles, net.config.n_inputs), dtype=np.float32)
    rewards = rng.uniform(-1, 1, cycles)
    n, d, a = ref.n, len(ref.d_weight), len(ref.a_weight)
    total_spikes = 0
    max_aw = max_dw = 0.0
    for t in range(cycles):
        net.step(torch.from_numpy(currents[t]), float(rewards[t]))
        ref.step(currents[t], float(rewards[t]))
        ts = net.neurons.spike[:n].numpy()
        if not np.array_equal(ts, ref.spike):
            raise AssertionError(
                f"cycle {t}: spikes differ at rows {np.flatnonzero(ts != ref.spike)}"
            )
        total_spikes += int(ts.sum())
        aw = float(np.abs(net.axons.weight[:a].numpy() - ref.a_weight).max(initial=0.0))
        dw = float(np.abs(net.dendrites.weight[:d].numpy() - ref.d_weight).max(initial=0.0))
        max_aw, max_dw = max(max_aw, aw), max(max_dw, dw)
        if aw > 1e-5 or dw > 1e-5:
            raise AssertionError(
                f"cycle {t}: weights differ by {aw:.2e} (axons) {dw:.2e} (dendrites)"
            )
        if any(ref.last_checks):
            raise AssertionError(f"cycle {t}: structural test fired {ref.last_checks} when frozen")
    return {
        "cycles": cycles,
        "spikes": total_spikes,
        "max_axon_weight_diff": max_aw,
        "max_dendrite_weight_diff": max_dw,
    }


if __name__ == "__main__":
    torch.set_num_threads(1)
    network = grow_network()
    s = network.summary()
    print(f"network: {s.neurons} neurons, {s.excitatory_axons + s.inhibitory_axons} axons")
    print(check_agreement(network, cycles=500))
