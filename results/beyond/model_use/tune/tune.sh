#!/usr/bin/env bash
# mbpge tune, once for real (issue 43): 8 trials on seed 11, 25k real steps each unless ASHA
# stops them (evaluation every 5k, grace 10k), one trial at a time, one torch thread.
set -e
cd "$(dirname "$0")"
../../../../.venv/bin/mbpge tune --algo mbpge-plus-nr5 --task HalfCheetah --horizon 1000 \
    --space space.yaml --trials 8 --steps 25000 --eval-every 5000 --grace 10000 --seed 11 \
    --out runs
