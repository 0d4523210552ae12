# pernn: the ONLY configuration file. One top-level section per stage (DVC tracks each stage's
# keys, so changing a key reruns only the stages that read it), plus shared sections.

tracking:
  uri: sqlite:///mlflow.db        # MLflow tracking store at the repository root (gitignored)
  enabled: true

# --- partition_flux: nighttime partitioning, REddyProc sMRFluxPartition (docs/partitioning.md) --
# Defaults are REddyProc's (Reichstein et al. 2005); temperatures in Kelvin, windows in days.
partition_flux:
  night_rule: reddyproc           # reddyproc: Rg <= 10 W m-2 and potential radiation == 0;
                                  # paper: Rg < 20 W m-2
  use_solar_time: true            # potential radiation in solar time (REddyProc's default)
  e0_scope: year                  # year: one E0 per calendar year; record: one for the whole record
  e0_window_half_days: 7          # E0 windows span day-7..day+7 (15 days; REddyProc WinDays)
  e0_step_days: 5                 # E0 window centres every 5 days (DayStep)
  e0_min_points: 7                # a window is fitted with >= 7 night records (REddyProc: > 6)
  e0_min_temp_range_k: 5.0        # ... and a temperature range >= 5 K (TempRange)
  e0_min_k: 30.0                  # accepted when E0 - SE > 30 K ...
  e0_max_k: 450.0                 # ... and E0 + SE < 450 K (MinE0 / MaxE0)
  e0_max_rel_se: null             # extra limit on SE/E0 (the paper's 0.5); null: REddyProc's rule
  e0_n_best: 3                    # E0 = mean of the 3 accepted windows with the smallest SE
  e0_trim_percent: 5.0            # refit without residuals below the 5th / above the 95th percentile
  e0_fallback: error              # < 3 accepted windows in a year: error (REddyProc stops) or
                                  # record (use the whole-record E0, flagged fallback_record)
  rb_window_half_days: 3          # rb windows span day-3..day+3 (7 days; sRegrRref WinDays)
  rb_step_days: 4                 # rb window centres every 4 days
  rb_min_points: 3                # an rb window is fitted with >= 3 night records (REddyProc: > 2)
  tref_k: 288.15                  # Lloyd-Taylor reference temperature, 15 degC
  t0_k: 227.13                    # Lloyd-Taylor T0, -46.02 degC
