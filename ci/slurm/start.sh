#!/usr/bin/env bash
# Starts a one-node Slurm cluster on this machine (as root), installing slurm-wlm and munge
# with apt-get when they are missing:
#
#   ci/slurm/start.sh [DIR]     # default DIR: /tmp/demcal-slurm
#   export SLURM_CONF=DIR/slurm.conf
#
# The cluster's config, state, logs and the ids of the processes it started are in DIR;
# ci/slurm/stop.sh DIR stops exactly those processes.
set -euo pipefail
dir="${1:-/tmp/demcal-slurm}"
here="$(cd "$(dirname "$0")" && pwd)"
if ! command -v slurmctld >/dev/null || ! command -v munged >/dev/null; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge >/dev/null
fi
mkdir -p "$dir/state" "$dir/spool" /run/munge /var/lib/munge /var/log/munge
: > "$dir/pids"
[ -s /etc/munge/munge.key ] || {
    dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
    chmod 400 /etc/munge/munge.key
}
# One munged per machine: start it only when its socket does not answer.
if ! munge -n >/dev/null 2>&1; then
    munged --force --pid-file="$dir/munged.pid"
    cat "$dir/munged.pid" >> "$dir/pids"
fi
host="$(hostname -s)"
sed -e "s|@DIR@|$dir|g" -e "s|@HOST@|$host|g" -e "s|@CPUS@|$(nproc)|g" \
    -e "s|@CTLD_PORT@|${DEMCAL_SLURMCTLD_PORT:-6817}|g" \
    -e "s|@SLURMD_PORT@|${DEMCAL_SLURMD_PORT:-6818}|g" \
    "$here/slurm.conf.in" > "$dir/slurm.conf"
export SLURM_CONF="$dir/slurm.conf"
slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 100); do
    [ -s "$dir/slurmctld.pid" ] && [ -s "$dir/slurmd.pid" ] && break
    sleep 0.1
done
cat "$dir/slurmctld.pid" "$dir/slurmd.pid" >> "$dir/pids"
# Ready when the node takes jobs.
for _ in $(seq 300); do
    if sinfo -h -o %t 2>/dev/null | grep -qx 'idle'; then
        echo "slurm up: SLURM_CONF=$SLURM_CONF (pids $(tr '\n' ' ' < "$dir/pids"))"
        exit 0
    fi
    sleep 0.2
done
echo "slurm did not come up; see $dir/slurmctld.log and $dir/slurmd.log" >&2
exit 1
