# Robustness Monte Carlo: every classic controller on 50 plants drawn from a ±20 % box around
# the nominal model (one plant per seed; the controllers and the observer keep the nominal
# model), on the staircase and the random set-points, next to the nominal plant.
#   sma-gym sweep sweeps/robustness.yml [--address HEAD:6379]
name: robustness
evaluate:
  controllers: [lqr, pole-placement, sliding-mode, pid]
  plants:
    nominal: {}
    box20:
      randomize: {h0: [16.0, 24.0], c_p: [670.0, 1005.0], m_load: [0.024, 0.036], k_s: [0.08, 0.12]}
  scenarios: [staircase, random-setpoints]
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24,
          25, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39, 40, 41, 42, 43, 44, 45, 46, 47, 48, 49]
  group_by: [controller, plant]
  metrics: [rmse_deg, energy_J, peak_T_C, time_over_T_max_s]
