# How degraded communication changes docking: modem presets from ideal through
# optical to acoustic, x no / Bernoulli / bursty (Gilbert-Elliott) fragment loss
# from 0 to 30 %, x seeds (each link's loss RNG). 4 x 5 x 2 = 40 runs of 60 s
# simulated on the tuned `docking` scenario (which docks in 31.1 s on an ideal link).
#
#   cosim campaign comms_degradation --out results/comms -j 2
#   cosim report results/comms
#
# Sized for the fast solver backend (`controller.backend: fast`): see
# docs/campaign.md for the measured wall time. With the reference `ipopt`
# backend (--set controller.backend=ipopt) it takes hours.
# The report of that run: docs/campaign/report.md.
name: comms_degradation
description: >
  Modem preset (ideal -> optical BlueComm 200 -> acoustic 0.5 Mbit/s at 60 m -> acoustic EvoLogics S2C R)
  x fragment loss (none, Bernoulli 10 % / 30 %, bursty Gilbert-Elliott 10 % / 30 % stationary) x 2 seeds,
  docking scenario, 60 s simulated, paper encoding (float32 eta + theta).
base: docking
set:
  duration_s: 60
  controller.backend: fast
  network.encoding: paper
figures: false            # per-run PNGs off: 40 runs; the report draws the campaign figures
sweep:
  mode: grid
  axes:
    network.preset:
      values: [ideal, optical_bluecomm200, acoustic_paper_60m, acoustic_evologics_s2c_r]
      labels: [ideal, optical 10M, acoustic 0.5M, acoustic 13.9k]
    network.loss:
      # Gilbert-Elliott stationary loss p / (p + r); mean burst 1/r fragments (here 5).
      values:
        - {kind: none}
        - {kind: bernoulli, p: 0.10}
        - {kind: bernoulli, p: 0.30}
        - {kind: gilbert_elliott, p: 0.0222, r: 0.2}
        - {kind: gilbert_elliott, p: 0.0857, r: 0.2}
      labels: [no loss, bernoulli 10%, bernoulli 30%, bursty 10%, bursty 30%]
    seed: [0, 1]
