# Figures the paper prints, read by the reports that put ours beside them.
upscale:  # MBPGE's total / real samples at 4e5 real steps, as printed in the text on Fig. 1e
  Hopper: 10.62
  Swimmer: 4.62
  HalfCheetah: 2.44
  Walker2d: 1.94
