# Which negotiation docks over which modem, and what it costs on the wire: modem presets from
# ideal to the WHOI Micro-Modem x protocol settings x Bernoulli fragment loss x seeds.
# 5 x 5 x 4 x 2 = 200 runs of 65 s simulated (2 x the ideal-link t_dock of `docking`, and the
# 1 s hold) on the `docking_acoustic` scenario (the `docking` geometry and tuning).
#
#   cosim campaign acoustic_protocols --out results/acoustic -j 2
#   cosim report results/acoustic
#
# The report of that run: docs/acoustic_protocols/report.md. How long it took (51 min with -j 2 on the
# shared 2-core machine, in two parts with --resume) and what it shows: docs/links.md.
name: acoustic_protocols
description: >
  Modem preset (ideal, optical BlueComm 200, acoustic 0.5 Mbit/s at 60 m, EvoLogics S2C R 13.9 kbit/s,
  WHOI Micro-Modem 5.4 kbit/s) x protocol (the paper's L = 15 rounds; the delay-tolerant negotiation over
  TDMA as docking_acoustic ships it; the same with unscaled dual steps; with event-triggered sending; over
  CSMA instead of TDMA) x Bernoulli fragment loss (0, 3, 10, 30 %) x 2 seeds, docking_acoustic scenario, 65 s.
base: docking_acoustic
set:
  duration_s: 65
  controller.backend: fast
figures: false            # per-run PNGs off: 200 runs; the report draws the campaign figures
sweep:
  mode: grid
  axes:
    network.preset:
      values: [ideal, optical_bluecomm200, acoustic_paper_60m, acoustic_evologics_s2c_r, acoustic_whoi_micromodem]
      labels: [ideal, optical 10M, acoustic 0.5M, EvoLogics 13.9k, WHOI 5.4k]
    protocol:
      set:
        # Algorithm 1 as comms_degradation runs it: 15 rounds per step, float32 plans, no MAC, FIFO queue
        - {negotiation: {protocol: paper}, network.encoding: paper, network.mac: none,
           network.queue_policy: drop_tail, network.topology: per_edge}
        # docking_acoustic as shipped
        - {}
        # the same without scaling the dual steps with the exchange period
        - {negotiation.dual_step_scale: fixed, negotiation.dual_step_gain: 1.0}
        # event-triggered: send only when the plan moved 2 cm since the last transmission, or every 10 periods
        - {negotiation.send_threshold_m: 0.02, negotiation.keepalive_rounds: 10}
        # random access instead of TDMA: CSMA-CA (10 ms back-off unit, IEEE 802.15.4 exponents), a send every 4 periods
        - {network.mac: csma, negotiation.send_period_rounds: 4}
      labels: [paper, DT TDMA, DT TDMA unscaled, DT TDMA event, DT CSMA]
    network.loss:
      values:
        - {kind: none}
        - {kind: bernoulli, p: 0.03}
        - {kind: bernoulli, p: 0.10}
        - {kind: bernoulli, p: 0.30}
      labels: [no loss, 3 %, 10 %, 30 %]
    seed: [0, 1]
