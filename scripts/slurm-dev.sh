#!/usr/bin/env bash
# A throwaway single-node Slurm cluster on this machine, for trying `dembpo experiment --backend
# slurm` and for the test suite (shell/tests/slurm.rs, scripts/test.sh).
#
#   scripts/slurm-dev.sh up      install Debian's slurm-wlm and munge when missing (apt-get),
#                                start munged, slurmctld and slurmd; nothing happens when the
#                                cluster is already up
#   scripts/slurm-dev.sh down    cancel its jobs, stop the daemons, remove its folder
#   scripts/slurm-dev.sh status  exit 0 when it is up (and say so), 1 when not
#
# Needs root (slurmd starts jobs as their owner) and, to install, apt-get. The daemons run
# without systemd, from one folder ($DEMBPO_SLURM_DIR, default /tmp/dembpo-slurm) that holds
# slurm.conf, the munge key and socket, the state and the logs, on ports 16817/16818 so that they
# do not meet a real Slurm. The node is this machine: all its CPUs (nproc) and its memory, one
# partition `dev`; select/cons_tres with CR_CPU (a job's --mem is accepted, not enforced),
# proctrack/linuxproc, no accounting (sacct has nothing to say; squeue does).
#
# Slurm's commands find the cluster through SLURM_CONF=$DEMBPO_SLURM_DIR/slurm.conf; when the
# machine has no /etc/slurm/slurm.conf, `up` links it there too, so sbatch and squeue work
# without it (and `down` removes the link).
set -euo pipefail

dir=${DEMBPO_SLURM_DIR:-/tmp/dembpo-slurm}
conf="$dir/slurm.conf"
etc_conf=/etc/slurm/slurm.conf
export SLURM_CONF="$conf"

say() { printf 'slurm-dev: %s\n' "$*" >&2; }
die() { say "$*"; exit 1; }

alive() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

is_up() {
  alive "$dir/munged.pid" && alive "$dir/slurmctld.pid" && alive "$dir/slurmd.pid" &&
    scontrol ping >/dev/null 2>&1 &&
    sinfo -h -N -o %T 2>/dev/null | grep -Eq '^(idle|mixed|allocated)'
}

install() {
  command -v apt-get >/dev/null || die "slurmctld, slurmd or munged missing and there is no apt-get to install them (Debian's slurm-wlm and munge)"
  say "installing Debian's slurm-wlm and munge (apt-get)"
  local start=$SECONDS
  # the packages' own start scripts are not wanted (no systemd here; the daemons start below)
  if ! DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
      slurm-wlm munge >"${TMPDIR:-/tmp}/slurm-dev-apt.log" 2>&1; then
    DEBIAN_FRONTEND=noninteractive apt-get update -q >>"${TMPDIR:-/tmp}/slurm-dev-apt.log" 2>&1 || true
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
      slurm-wlm munge >>"${TMPDIR:-/tmp}/slurm-dev-apt.log" 2>&1 ||
      { tail -n 20 "${TMPDIR:-/tmp}/slurm-dev-apt.log" >&2; die "apt-get could not install slurm-wlm and munge"; }
  fi
  say "installed in $((SECONDS - start)) s"
}

stop_pid() { # pid file, name
  alive "$1" || { rm -f "$1"; return 0; }
  local pid; pid=$(cat "$1")
  kill "$pid" 2>/dev/null || true
  for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || { rm -f "$1"; return 0; }; sleep 0.1; done
  say "$2 (pid $pid) did not stop within 10 s; killing it"
  kill -9 "$pid" 2>/dev/null || true
  rm -f "$1"
}

down() {
  if alive "$dir/slurmctld.pid"; then
    # jobs first, so that no job step outlives its slurmd
    scancel --full --quiet --user="$(id -un)" 2>/dev/null || true
    for _ in $(seq 150); do
      [ -z "$(squeue -h -o %A 2>/dev/null)" ] && break
      sleep 0.2
    done
  fi
  stop_pid "$dir/slurmd.pid" slurmd
  stop_pid "$dir/slurmctld.pid" slurmctld
  stop_pid "$dir/munged.pid" munged
  if [ -L "$etc_conf" ] && [ "$(readlink "$etc_conf")" = "$conf" ]; then rm -f "$etc_conf"; fi
  rm -rf "$dir"
}

up() {
  [ "$(id -u)" = 0 ] || die "needs root (slurmd runs jobs as their owner)"
  if is_up; then
    say "already up ($conf)"
    return 0
  fi
  # a cluster half up (a daemon died, a stale folder) starts again from nothing
  [ -d "$dir" ] && down
  command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v munged >/dev/null &&
    command -v sbatch >/dev/null || install

  local start=$SECONDS host cpus mem
  host=$(hostname -s)
  cpus=$(nproc)
  mem=$(awk '/^MemTotal:/ { printf "%d", $2 / 1024 * 0.9 }' /proc/meminfo)
  mkdir -p "$dir"/munge "$dir"/ctld "$dir"/spool "$dir"/jobs
  chmod 700 "$dir"/munge

  mungekey --create --keyfile="$dir/munge/munge.key" 2>/dev/null ||
    { dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none; }
  chmod 600 "$dir/munge/munge.key"
  munged --force --key-file="$dir/munge/munge.key" --socket="$dir/munge/munge.socket" \
    --pid-file="$dir/munged.pid" --log-file="$dir/munged.log" --seed-file="$dir/munge/seed" ||
    die "munged did not start; see $dir/munged.log"

  cat >"$conf" <<EOF
# written by scripts/slurm-dev.sh: a single-node development cluster
ClusterName=dembpo-dev
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
CredType=cred/munge
# cred_expire: how long a requeued job waits before it may start again (default 120 s). The
# wait is what keeps a restart off the node until the revoked credential of its last start has
# expired; a test that starts it sooner can have it killed ("Job credential revoked").
AuthInfo=socket=$dir/munge/munge.socket,cred_expire=10
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$dir/ctld
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
SlurmdParameters=config_overrides
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
# a job whose begin time has passed (a requeued one) starts within a second or two, rather than
# at the next of the default 30-s backfill and 60-s main passes
SchedulerParameters=bf_interval=1,sched_interval=2
MpiDefault=none
SwitchType=switch/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
ReturnToService=2
KillWait=30
MinJobAge=600
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=dev Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
  if [ ! -e "$etc_conf" ] && [ ! -L "$etc_conf" ]; then
    mkdir -p "$(dirname "$etc_conf")"
    ln -s "$conf" "$etc_conf"
  fi
  slurmctld -f "$conf" -i || die "slurmctld did not start; see $dir/slurmctld.log"
  slurmd -f "$conf" || die "slurmd did not start; see $dir/slurmd.log"
  for _ in $(seq 300); do
    is_up && break
    sleep 0.1
  done
  is_up || { tail -n 20 "$dir/slurmctld.log" "$dir/slurmd.log" >&2 || true; die "the node did not come up within 30 s"; }
  say "up in $((SECONDS - start)) s: $(sinfo -V), node $host with $cpus CPUs and $mem MB, partition dev; SLURM_CONF=$conf"
  if [ "$(readlink "$etc_conf" 2>/dev/null)" != "$conf" ]; then
    say "$etc_conf belongs to another Slurm: export SLURM_CONF=$conf to use this one"
  fi
}

case "${1:-}" in
  up) up ;;
  down) down; say "down" ;;
  status) if is_up; then say "up ($conf)"; else say "not up"; exit 1; fi ;;
  *) echo "usage: $0 up|down|status" >&2; exit 2 ;;
esac
