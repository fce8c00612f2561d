# The published rows of the standard benchmark's report (mbpge.experiments.standard):
# per method, task and real-step mark, the value of each 'seed' row of the source file at the
# logged step nearest the mark (ties to the earlier), transcribed by hand, rounded to 0.01.
# Not re-run here.  Where an MBPO file's middle curve was not read, the mean of the two curves
# around it (the curves are evenly spaced).
source: {repository: 4kubo/erl_lib, commit: 6d23b5b6, files: 'results/main/gym/{mbpo,sac,esvg}/<Task>.csv',
  what: 'the DHMBPO paper''s Figure 2 and Table 1: test returns of 1000-step episodes. SAC and DHMBPO
    (''esvg'') log 8 seeds every 10k steps on Gymnasium v4.', mbpo: 'MBPO''s files hold 5 curves evenly
    spaced around their middle one (a mean and bands, not 5 seeds), whose mean is that middle curve. They
    run to 125k (Hopper), 300k (Walker2d) and 400k (HalfCheetah), the MBPO paper''s own budgets, so they
    are likely the MBPO authors'' published curves; which simulator version made them is not stated in
    the repository.'}
runs:
  DHMBPO:
    HalfCheetah:
      50000: [10037.44, 4648.02, 11114.62, 6970.98, 4065.88, 9874.85, 9808.87, 2330.15]
      100000: [12017.95, 9110.05, 10146.99, 11501.17, 9962.54, 12160.09, 11721.66, 2406.54]
    Hopper:
      50000: [3584.34, 3242.33, 3508.4, 3565.04, 3685.04, 3306.34, 3371.64, 3494.15]
      100000: [3650.84, 3400.16, 3650.93, 3766.44, 2126.87, 3573.3, 3500.36, 3522.63]
    Walker2d:
      50000: [4278.15, 5021.42, 1165.48, 5083.78, 3992.86, 6017.56, 3916.25, 4633.12]
      100000: [5249.91, 6953.45, 8394.12, 5527.97, 6571.09, 6284.68, 7350.05, 5323.95]
  MBPO:
    HalfCheetah:
      50000: [7962.94]
      100000: [9553.35]
    Hopper:
      50000: [571.55, 1136.79, 1702.04, 2267.28, 2832.53]
      100000: [2842.74, 3078.93, 3315.12, 3551.31, 3787.51]
    Walker2d:
      50000: [835.66]
      100000: [3475.53]
  SAC:
    HalfCheetah:
      50000: [6377.67, 5451.65, 5187.15, 5985.13, 6059.89, 5234.92, 6471.64, 5092.16]
      100000: [7598.6, 6617.96, 6529.88, 7350.05, 8080.53, 6609.49, 7156.54, 6369.31]
    Hopper:
      50000: [811.42, 769.3, 2027.93, 172.05, 399.38, 2742.68, 933.52, 1145.95]
      100000: [3073.9, 2843.35, 2466.85, 764.26, 2847.68, 3075.84, 3191.06, 3074.61]
    Walker2d:
      50000: [2119.71, 367.91, 302.32, 336.8, 1943.57, 2627.61, 233.23, 118.11]
      100000: [540.82, 13.0, 356.99, 228.61, 3622.12, 995.17, 800.33, 1802.19]
