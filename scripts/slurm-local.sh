#!/usr/bin/env bash
# A single-node Slurm cluster on this host, for the sweep tests and for trying `loci sweep`
# without a real cluster.
#
#   scripts/slurm-local.sh up   [DIR]   start munged, slurmctld and slurmd; print the
#                                       environment to use (SLURM_CONF=DIR/slurm.conf)
#   scripts/slurm-local.sh down [DIR]   stop them and remove DIR
#   scripts/slurm-local.sh env  [DIR]   print `export SLURM_CONF=…` for a running cluster
#
# DIR (default: $LOCI_SLURM_DIR, else /tmp/loci-slurm) holds everything: the munge key and
# socket, slurm.conf, state, spool and logs. Nothing outside DIR is written, no system
# service is touched, and `down` leaves no process running. Needs Debian's `slurm-wlm` and
# `munge` packages (`apt-get install -y slurm-wlm munge`). The cluster has one node with this
# host's CPUs and memory and one partition, `local`; there is no accounting database, so
# `sacct` is unavailable (`loci sweep status` falls back to `squeue` and its own markers).
# Ports: $LOCI_SLURM_PORT (slurmctld) and the next one (slurmd); default a free pair found
# at start.
set -euo pipefail

cmd="${1:-}"
dir="${2:-${LOCI_SLURM_DIR:-/tmp/loci-slurm}}"

die() { echo "slurm-local: $*" >&2; exit 1; }

need() {
  for b in munged slurmctld slurmd sbatch squeue scontrol; do
    command -v "$b" >/dev/null 2>&1 || PATH="$PATH:/usr/sbin" command -v "$b" >/dev/null 2>&1 ||
      die "$b not found: install Debian's slurm-wlm and munge (apt-get install -y slurm-wlm munge)"
  done
  export PATH="$PATH:/usr/sbin"
}

free_port_pair() {
  python3 - <<'EOF'
import socket
for _ in range(200):
    s = socket.socket(); s.bind(("127.0.0.1", 0)); p = s.getsockname()[1]; s.close()
    if p >= 65535:
        continue
    t = socket.socket()
    try:
        t.bind(("127.0.0.1", p + 1)); t.close(); print(p); break
    except OSError:
        t.close()
EOF
}

stop_pid_file() {
  local f="$1"
  [ -f "$f" ] || return 0
  local pid
  pid="$(cat "$f" 2>/dev/null || true)"
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
    kill "$pid" 2>/dev/null || true
    for _ in $(seq 50); do
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.1
    done
    kill -9 "$pid" 2>/dev/null || true
  fi
  rm -f "$f"
}

wait_for() {
  local what="$1" tries="$2"
  shift 2
  for _ in $(seq "$tries"); do
    if "$@" >/dev/null 2>&1; then return 0; fi
    sleep 0.2
  done
  return 1
}

up() {
  need
  [ -e "$dir/slurm.conf" ] && die "$dir already holds a cluster (scripts/slurm-local.sh down $dir first)"
  mkdir -p "$dir"
  dir="$(cd "$dir" && pwd)"
  chmod 0700 "$dir"
  mkdir -p "$dir/munge" "$dir/state" "$dir/spool" "$dir/log"
  chmod 0700 "$dir/munge"

  # munge: a fresh key, a private socket.
  dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none
  chmod 0400 "$dir/munge/munge.key"
  munged --force \
    --key-file="$dir/munge/munge.key" \
    --socket="$dir/munge/munge.socket" \
    --pid-file="$dir/munge/munged.pid" \
    --log-file="$dir/log/munged.log" \
    --seed-file="$dir/munge/munged.seed"
  wait_for munged 50 test -S "$dir/munge/munge.socket" || die "munged did not start (see $dir/log/munged.log)"

  local port="${LOCI_SLURM_PORT:-$(free_port_pair)}"
  [ -n "$port" ] || die "no free port pair on 127.0.0.1"
  local cpus mem_mb user host
  cpus="$(nproc)"
  mem_mb="$(awk '/MemTotal/ { printf "%d", $2 / 1024 * 0.9 }' /proc/meminfo)"
  user="$(id -un)"
  host="$(hostname -s)"
  cat > "$dir/slurm.conf" <<EOF
# Written by scripts/slurm-local.sh: a single-node cluster in $dir.
ClusterName=loci-local
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=$user
SlurmdUser=$user
AuthType=auth/munge
AuthInfo=socket=$dir/munge/munge.socket
CredType=cred/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
LaunchParameters=use_interactive_step
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
SchedulerType=sched/backfill
SchedulerParameters=sched_interval=1
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
MinJobAge=600
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
NodeName=localnode NodeHostname=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=local Nodes=localnode Default=YES MaxTime=INFINITE State=UP
EOF
  export SLURM_CONF="$dir/slurm.conf"
  slurmctld -f "$SLURM_CONF" -i
  wait_for slurmctld 100 scontrol ping || die "slurmctld did not answer (see $dir/log/slurmctld.log)"
  slurmd -f "$SLURM_CONF" -N localnode
  # The node is up once sinfo reports it idle (or mixed/allocated).
  for _ in $(seq 150); do
    state="$(sinfo -h -N -n localnode -o %t 2>/dev/null || true)"
    case "$state" in idle*|mix*|alloc*) break ;; esac
    sleep 0.2
  done
  case "${state:-}" in
    idle*|mix*|alloc*) ;;
    *) die "slurmd did not register (node state '${state:-?}'; see $dir/log/slurmd.log)" ;;
  esac
  echo "slurm-local: up in $dir ($cpus CPUs, $mem_mb MB, partition local, port $port)" >&2
  echo "export SLURM_CONF=$dir/slurm.conf"
}

down() {
  [ -d "$dir" ] || { echo "slurm-local: nothing in $dir" >&2; return 0; }
  dir="$(cd "$dir" && pwd)"
  if [ -f "$dir/slurm.conf" ] && command -v scancel >/dev/null 2>&1; then
    SLURM_CONF="$dir/slurm.conf" timeout 5 scancel --user="$(id -un)" >/dev/null 2>&1 || true
  fi
  stop_pid_file "$dir/slurmd.pid"
  stop_pid_file "$dir/slurmctld.pid"
  stop_pid_file "$dir/munge/munged.pid"
  # Job steps started by slurmd (slurmstepd) end with their jobs; make sure none is left.
  pkill -f "slurmstepd.*$dir" 2>/dev/null || true
  case "$dir" in
    /|/tmp|"$HOME") die "refusing to remove $dir" ;;
  esac
  rm -rf "$dir"
  echo "slurm-local: down ($dir removed)" >&2
}

case "$cmd" in
  up) up ;;
  down) down ;;
  env) [ -f "$dir/slurm.conf" ] || die "no cluster in $dir"; echo "export SLURM_CONF=$(cd "$dir" && pwd)/slurm.conf" ;;
  *) echo "usage: scripts/slurm-local.sh up|down|env [DIR]" >&2; exit 2 ;;
esac
