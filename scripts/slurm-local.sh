#!/usr/bin/env bash
# A single-node SLURM cluster (munge + slurmctld + slurmd, Debian packages) to try `jdof-pipe submit`
# on one machine: CI, or a laptop. Needs root and apt (Debian/Ubuntu); works without systemd.
#
#   scripts/slurm-local.sh install    apt-get install slurmctld slurmd slurm-client munge
#   scripts/slurm-local.sh start      install if needed, write the config, start the daemons, wait for idle
#   scripts/slurm-local.sh stop       stop the daemons this script started (by PID)
#   scripts/slurm-local.sh status     daemons, sinfo, squeue
#   scripts/slurm-local.sh conf       print the private config's path (clients: export SLURM_CONF=<it>)
#   scripts/slurm-local.sh run-test   start, run tests/test_slurm.py with JDOF_SLURM_TEST=1 (with $PYTHON,
#                                     else .venv/bin/python), stop (unless it was running before)
#
# State, logs, pid files and the config live in $JDOF_SLURM_DIR (default /tmp/jdof-slurm). The config
# is private ($JDOF_SLURM_DIR/slurm.conf, given to the daemons with -f and to clients as SLURM_CONF),
# on its own ports (6917/6918), so it runs beside a machine's own SLURM and never touches /etc/slurm.
# Pitfalls handled here: the node is named `localhost` (slurmd -N, so it need not match hostname);
# ReturnToService=2 so a restarted node comes back idle; /run/munge must exist and belong to munge;
# the controller state is wiped on start (no stale jobs from a previous run); a requeued job may
# restart after cred_expire=10 s instead of 120 (starting it sooner fails: "Job credential revoked"),
# and the scheduler looks at pending jobs every 1-2 s (bf_interval, sched_interval) instead of 30-60.
set -euo pipefail

DIR="${JDOF_SLURM_DIR:-/tmp/jdof-slurm}"
CONF="$DIR/slurm.conf"
export SLURM_CONF="$CONF"  # every client command below talks to this cluster, not the system's
CTLD_PORT="${JDOF_SLURM_CTLD_PORT:-6917}"
SLURMD_PORT="${JDOF_SLURM_SLURMD_PORT:-6918}"
MARK="# written by jdof-pipe scripts/slurm-local.sh"
PIDS="$DIR/started.pids"
# how long a requeued job waits before it may start again (SLURM's default: 120 s)
CRED_EXPIRE="${JDOF_SLURM_CRED_EXPIRE:-10}"

now() { date +%s.%N; }
since() { printf '%.1f' "$(echo "$(now) - $1" | bc)"; }
die() { echo "slurm-local: $*" >&2; exit 1; }
need_root() { [ "$(id -u)" = 0 ] || die "must run as root (it installs packages and starts daemons)"; }
alive() { [ -n "${1:-}" ] && kill -0 "$1" 2>/dev/null; }

installed() { command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v sbatch >/dev/null \
  && command -v munged >/dev/null; }

do_install() {
  need_root
  if installed; then echo "install: already installed"; return; fi
  local t0 rc_d=/usr/sbin/policy-rc.d ours=0
  t0=$(now)
  if [ ! -e "$rc_d" ]; then  # keep the packages' postinst from starting services (systemd or not)
    printf '#!/bin/sh\nexit 101\n' > "$rc_d"; chmod +x "$rc_d"; ours=1
  fi
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null \
    || { [ $ours = 1 ] && rm -f "$rc_d"; die "apt-get install failed"; }
  [ $ours = 1 ] && rm -f "$rc_d"
  echo "install: $(since "$t0") s"
}

write_conf() {
  if [ -e "$CONF" ] && ! grep -qF "$MARK" "$CONF"; then
    die "$CONF exists and was not written by this script; not touching it"
  fi
  local cpus mem
  cpus=$(nproc)
  mem=$(slurmd -C | sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p')
  mkdir -p "$DIR"
  cat > "$CONF" <<CONF
$MARK
ClusterName=jdoflocal
SlurmctldHost=localhost
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
AuthType=auth/munge
AuthInfo=cred_expire=$CRED_EXPIRE
CredType=cred/munge
MpiDefault=none
MailProg=/bin/true
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
SchedulerParameters=bf_interval=1,sched_interval=2
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
NodeName=localhost CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
CONF
}

running() { [ -s "$PIDS" ] && for p in $(cat "$PIDS"); do alive "$p" || return 1; done; }

do_start() {
  need_root
  if running; then echo "start: already running (pids $(tr '\n' ' ' < "$PIDS"))"; return; fi
  [ -s "$PIDS" ] && do_stop  # a half-dead previous cluster
  do_install
  local t0; t0=$(now)
  rm -rf "$DIR/state" "$DIR/spool"
  mkdir -p "$DIR/state" "$DIR/spool" "$DIR/log"
  : > "$PIDS"
  write_conf
  [ -s /etc/munge/munge.key ] || runuser -u munge -- mungekey --create
  install -d -o munge -g munge -m 755 /run/munge
  if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then  # no munged yet: start ours
    runuser -u munge -- /usr/sbin/munged
    cat /run/munge/munged.pid >> "$PIDS"
  fi
  slurmctld -f "$CONF"
  slurmd -f "$CONF" -N localhost
  for f in slurmctld slurmd; do
    for _ in $(seq 50); do [ -s "$DIR/$f.pid" ] && break; sleep 0.1; done
    cat "$DIR/$f.pid" >> "$PIDS"
  done
  for _ in $(seq 150); do sinfo -h -o %t 2>/dev/null | grep -qx idle && break; sleep 0.2; done
  if ! sinfo -h -o %t 2>/dev/null | grep -qx idle; then
    tail -n 30 "$DIR"/log/*.log >&2 || true
    do_stop
    die "the node did not become idle (logs above)"
  fi
  echo "start: $(since "$t0") s (pids $(tr '\n' ' ' < "$PIDS"); logs in $DIR/log)"
}

do_stop() {
  [ -s "$PIDS" ] || { echo "stop: nothing started by this script"; return 0; }
  local p
  # reverse order: slurmd, slurmctld, then munged (which the others talk to)
  for p in $(tac "$PIDS"); do alive "$p" && kill "$p" 2>/dev/null || true; done
  for p in $(cat "$PIDS"); do
    for _ in $(seq 100); do alive "$p" || break; sleep 0.1; done
    if alive "$p"; then kill -9 "$p" 2>/dev/null || true; fi
  done
  rm -f "$PIDS"
  echo "stop: daemons stopped"
}

do_status() {
  if running; then echo "daemons: running (pids $(tr '\n' ' ' < "$PIDS"))"; else echo "daemons: not running"; fi
  if command -v sinfo >/dev/null; then sinfo 2>/dev/null || true; squeue 2>/dev/null || true; fi
}

do_run_test() {
  local was_running=0 rc=0
  running && was_running=1
  do_start
  [ $was_running = 1 ] || trap do_stop EXIT
  cd "$(dirname "$0")/.."
  local py="${PYTHON:-}"
  [ -n "$py" ] || { [ -x .venv/bin/python ] && py=.venv/bin/python || py=python3; }
  JDOF_SLURM_TEST=1 SLURM_CONF="$CONF" "$py" -m pytest -q -s tests/test_slurm.py "$@" || rc=$?
  return $rc
}

case "${1:-}" in
  install) do_install ;;
  start) do_start ;;
  stop) do_stop ;;
  status) do_status ;;
  conf) echo "$CONF" ;;
  run-test) shift; do_run_test "$@" ;;
  *) sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; exit 2 ;;
esac
