#!/usr/bin/env bash
# A one-node SLURM cluster on this machine for the cluster tests (tests/cluster): munge, MariaDB
# and slurmdbd (sacct: submitit reads its jobs' states there), slurmctld and slurmd, one node with
# this machine's CPUs and memory in partition "debug". Installs Debian's packages where they are
# missing. Run it again: what runs is left alone. Where it cannot (not root, no apt-get) it says
# so and exits 0; the cluster tests then skip.
set -euo pipefail
say() { echo "start-slurm: $*"; }
up() { sinfo -h >/dev/null 2>&1 && sacct -n -X -S now >/dev/null 2>&1; }

if command -v sinfo >/dev/null && up; then
  say "SLURM already running ($(sinfo -h -o '%P %D node(s) %c CPUs %m MB' | head -n 1))"
  exit 0
fi
if [ "$(id -u)" != 0 ]; then
  say "not root: no SLURM started (the cluster tests skip)"
  exit 0
fi
packages=(slurm-wlm slurmdbd munge mariadb-server)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if ! command -v apt-get >/dev/null; then
    say "no apt-get to install ${missing[*]}: no SLURM started (the cluster tests skip)"
    exit 0
  fi
  say "installing ${missing[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" \
    >/dev/null
fi

host=$(hostname -s)
mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm /run/munge /run/mysqld
chown munge:munge /run/munge
chown mysql:mysql /run/mysqld
if [ ! -f /etc/slurm/slurm.conf ] || ! grep -q "ffrepro" /etc/slurm/slurm.conf; then
  # the node as slurmd sees it (CPUs, sockets, cores, RealMemory), in one partition
  node=$(slurmd -C | head -n 1)
  cat >/etc/slurm/slurm.conf <<EOF
# ffrepro's one-node test cluster (tests/cluster/start-slurm.sh)
ClusterName=ffrepro
SlurmctldHost=$host
SlurmUser=root
AuthType=auth/munge
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
AccountingStorageType=accounting_storage/slurmdbd
AccountingStorageHost=$host
ReturnToService=2
KillWait=10
DefMemPerCPU=1024
MinJobAge=60
$node
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
  cat >/etc/slurm/slurmdbd.conf <<EOF
# ffrepro's test cluster's accounting (tests/cluster/start-slurm.sh)
AuthType=auth/munge
DbdHost=$host
SlurmUser=root
StorageType=accounting_storage/mysql
StorageHost=localhost
StorageUser=root
StorageLoc=slurm_acct_db
LogFile=/var/log/slurm/slurmdbd.log
PidFile=/run/slurmdbd.pid
EOF
  chmod 600 /etc/slurm/slurmdbd.conf
fi

# wait up to $1 seconds for the command $2...
wait_for() {
  local seconds=$1
  shift
  for _ in $(seq $((seconds * 5))); do
    "$@" >/dev/null 2>&1 && return 0
    sleep 0.2
  done
  return 1
}
pgrep -x munged >/dev/null || runuser -u munge -- munged
pgrep -x mariadbd >/dev/null || {
  (runuser -u mysql -- mariadbd --skip-networking >/var/log/slurm/mariadb.log 2>&1 &)
  wait_for 30 mariadb -e 'select 1' || { say "MariaDB did not start (/var/log/slurm/mariadb.log)"; exit 1; }
}
pgrep -x slurmdbd >/dev/null || slurmdbd
wait_for 30 sacctmgr -n list cluster || { say "slurmdbd did not start (/var/log/slurm/slurmdbd.log)"; exit 1; }
sacctmgr -n list cluster format=cluster | grep -qw ffrepro || sacctmgr -i add cluster ffrepro >/dev/null
pgrep -x slurmctld >/dev/null || slurmctld
pgrep -x slurmd >/dev/null || slurmd
if ! wait_for 30 up; then
  say "SLURM did not come up (/var/log/slurm/)"
  exit 1
fi
scontrol update nodename="$host" state=resume >/dev/null 2>&1 || true  # (a node left down)
say "SLURM running ($(sinfo -h -o '%P %D node(s) %c CPUs %m MB' | head -n 1))"
