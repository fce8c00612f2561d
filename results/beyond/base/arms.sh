# Sourced by screen2.sh and screen3.sh: every (seed, task, arm) of "${arms[@]}" ("LABEL KEY=VALUE
# ...") as one `$S ... --set $B KEY=VALUE ...` command, run two at a time.
jobs() {
  for seed in 10 11 12; do
    for task in HalfCheetah Hopper Walker2d; do
      for arm in "${arms[@]}"; do
        set -- $arm
        label=$1; shift
        echo "$S --task $task --seed $seed --label ppo-$label --set $B $*"
      done
    done
  done
}
jobs | xargs -P 2 -I{} sh -c '{} > /dev/null 2>&1 || echo "FAILED: {}"'
