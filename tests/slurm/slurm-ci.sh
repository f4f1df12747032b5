#!/bin/bash
# A real single-node Slurm (slurmctld + slurmd, munge auth) in a private folder, for tests.
#
#   tests/slurm/slurm-ci.sh install          apt-get install slurm-wlm munge (root; skips what is there)
#   tests/slurm/slurm-ci.sh start DIR        write DIR/slurm.conf, start the daemons, wait for an idle node
#   tests/slurm/slurm-ci.sh stop DIR         stop exactly the daemons `start DIR` started
#
# Clients find the cluster through SLURM_CONF=DIR/slurm.conf (nothing is written to /etc/slurm); the
# ports are free ones picked at start and munged is a private one (own key and socket, AuthInfo in
# slurm.conf), so a Slurm or munge already on this machine is neither used nor disturbed.
# Made for Debian 12 as root without systemd or cgroups (a container, a CI runner).
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"

stop_pid() { # TERM one pid, wait up to 10 s, then KILL
    local pid=$1
    [[ -n $pid ]] && kill -0 "$pid" 2>/dev/null || return 0
    kill -TERM "$pid" 2>/dev/null || true
    for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || return 0; sleep 0.1; done
    kill -KILL "$pid" 2>/dev/null || true
}

free_port() {
    python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

munge_works() { munge -S "$1" -n </dev/null 2>/dev/null | unmunge -S "$1" >/dev/null 2>&1; }

case "${1:-}" in
install)
    missing=()
    for p in slurm-wlm munge; do
        dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'ok installed' || missing+=("$p")
    done
    if ((${#missing[@]})); then
        export DEBIAN_FRONTEND=noninteractive
        apt-get install -y -qq "${missing[@]}" >/dev/null 2>&1 ||
            { apt-get update -qq && apt-get install -y -qq "${missing[@]}" >/dev/null; }
    fi
    ;;
start)
    D="${2:?usage: $0 start DIR}"
    mkdir -p "$D/state" "$D/spool"
    # private munged, in a folder of the munge user's (the caller's folder may not be reachable)
    M="$(mktemp -d /tmp/pdcdem-munge.XXXXXX)"
    echo "$M" >"$D/munge.dir"
    /usr/sbin/mungekey --create --keyfile="$M/munge.key"
    chown -R munge:munge "$M"
    chmod 0755 "$M" # munged wants its socket folder searchable by all
    chmod 0400 "$M/munge.key"
    # munged refuses to run as root; it daemonizes and writes its pid file
    runuser -u munge -- /usr/sbin/munged --socket="$M/munge.socket" --key-file="$M/munge.key" \
        --pid-file="$M/munged.pid" --seed-file="$M/munged.seed" --log-file="$M/munged.log"
    for _ in $(seq 50); do munge_works "$M/munge.socket" && break; sleep 0.1; done
    munge_works "$M/munge.socket" || { echo "slurm-ci: munged did not start" >&2; cat "$M/munged.log" >&2; exit 1; }
    cat "$M/munged.pid" >"$D/munged.ourpid"
    # every core of the machine (GNU nproc would count OMP_NUM_THREADS of the caller's environment)
    sed -e "s|@DIR@|$D|g" -e "s|@CTLD_PORT@|$(free_port)|" -e "s|@SLURMD_PORT@|$(free_port)|" \
        -e "s|@CPUS@|$(env -u OMP_NUM_THREADS -u OMP_THREAD_LIMIT nproc)|g" -e "s|@MUNGE_SOCKET@|$M/munge.socket|g" "$HERE/slurm.conf.in" >"$D/slurm.conf"
    export SLURM_CONF="$D/slurm.conf"
    # foreground daemons (-D) in the background: their PIDs are exactly what `stop` ends
    nohup /usr/sbin/slurmctld -D -f "$SLURM_CONF" >"$D/slurmctld.out" 2>&1 &
    echo $! >"$D/slurmctld.ourpid"
    nohup /usr/sbin/slurmd -D -N localhost -f "$SLURM_CONF" >"$D/slurmd.out" 2>&1 &
    echo $! >"$D/slurmd.ourpid"
    st=
    for _ in $(seq 120); do
        st=$(sinfo -h -N -o '%t' 2>/dev/null | head -1 || true)
        [[ $st == idle ]] && break
        sleep 0.5
    done
    if [[ $st != idle ]]; then
        echo "slurm-ci: node not idle after 60 s: '$st'" >&2
        tail -n 30 "$D"/*.log "$D"/*.out >&2 || true
        exit 1
    fi
    ;;
stop)
    D="${2:?usage: $0 stop DIR}"
    export SLURM_CONF="$D/slurm.conf"
    # end this cluster's jobs first: their slurmstepd processes outlive slurmd otherwise
    if [[ -f $SLURM_CONF ]] && kill -0 "$(cat "$D/slurmctld.ourpid" 2>/dev/null || echo x)" 2>/dev/null; then
        jobs=$(squeue -h -o %i 2>/dev/null || true)
        if [[ -n $jobs ]]; then
            # shellcheck disable=SC2086
            scancel --full $jobs 2>/dev/null || true
            for _ in $(seq 40); do [[ -z $(squeue -h -o %i 2>/dev/null) ]] && break; sleep 0.5; done
        fi
    fi
    for d in slurmd slurmctld munged; do
        stop_pid "$(cat "$D/$d.ourpid" 2>/dev/null || true)"
        rm -f "$D/$d.ourpid"
    done
    # anything left of this cluster (job steps whose slurmd is gone, their tasks) carries its
    # SLURM_CONF in its environment: end exactly those processes
    # (never this script or its callers, which may have SLURM_CONF set too)
    mine=" " pid=$$
    while ((pid > 1)); do
        mine+="$pid "
        pid=$(awk '{print $4}' "/proc/$pid/stat" 2>/dev/null || echo 1)
    done
    left=()
    for p in /proc/[0-9]*; do
        pid=${p#/proc/}
        [[ $mine != *" $pid "* ]] || continue
        { tr '\0' '\n' <"$p/environ"; } 2>/dev/null | grep -qxF "SLURM_CONF=$SLURM_CONF" && left+=("$pid")
    done
    if ((${#left[@]})); then
        echo "slurm-ci: ending ${#left[@]} leftover process(es) of this cluster: ${left[*]}" >&2
        for pid in "${left[@]}"; do stop_pid "$pid"; done
    fi
    if [[ -f $D/munge.dir ]]; then
        rm -rf "$(cat "$D/munge.dir")"
        rm -f "$D/munge.dir"
    fi
    ;;
*)
    echo "usage: $0 install | start DIR | stop DIR" >&2
    exit 2
    ;;
esac
