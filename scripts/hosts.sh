#!/usr/bin/env bash
# Several "hosts" on one Linux machine, for trying and testing twinlayer
# across hosts: each host is a network namespace of its own (its own
# interfaces, addresses and loopback) and a mount namespace of its own with a
# private /dev/shm and /tmp, so that nothing passes between hosts but what
# crosses the network (no shared memory, no files of runs). The hosts are
# joined by veth pairs to a bridge in a switch namespace: host i of the list
# is 10.77.0.i/24 on its eth0. Nothing is added to this machine's own network
# stack. Needs root and iproute2 (`ip`), util-linux (`unshare`, `nsenter`).
#
#   scripts/hosts.sh up main edge cloud      # three hosts: 10.77.0.1, .2, .3
#   scripts/hosts.sh on edge twinlayer host --listen quic/10.77.0.2:7447 --name edge --keys ca/edge
#   scripts/hosts.sh on main twinlayer run paper --hosts hosts.toml
#   scripts/hosts.sh cut edge                # unplug edge's cable (heal: plug it back)
#   scripts/hosts.sh down                    # kill what runs on them, remove them
#
# Options (before the command): --prefix P names this set of hosts (default
# `tl`; the suite uses one per test, so sets never meet). `up` takes --keep
# DIR (repeatable): a folder under /tmp that stays visible inside the hosts
# (the folder you work in, if it is under /tmp; the binary's folder).
set -euo pipefail

prefix=tl
keep=()
while [ $# -gt 0 ]; do
  case "$1" in
    --prefix) prefix=$2; shift 2 ;;
    --keep) keep+=("$(realpath -m "$2")"); shift 2 ;;
    *) break ;;
  esac
done
cmd=${1:-help}
shift || true
state=/run/twinlayer-hosts/$prefix

die() { echo "hosts.sh: $*" >&2; exit 2; }
need_root() { [ "$(id -u)" -eq 0 ] || die "must run as root (network and mount namespaces)"; }
netns() { echo "$prefix-$1"; }
hosts() { [ -f "$state/hosts" ] && cat "$state/hosts"; }
known() { hosts | grep -qx "$1" || die "no host $1 in set $prefix (hosts: $(hosts | tr '\n' ' '))"; }

up() {
  need_root
  [ $# -ge 1 ] || die "up needs at least one host name"
  [ $# -le 200 ] || die "at most 200 hosts"
  command -v ip >/dev/null || die "iproute2 (ip) is not installed"
  [ ! -e "$state" ] || die "set $prefix is up already (scripts/hosts.sh --prefix $prefix down)"
  mkdir -p "$state"
  # The mount namespaces are kept as bind mounts of their files, which must
  # sit on a private mount.
  mount --bind "$state" "$state"
  mount --make-private "$state"
  : >"$state/hosts"
  local sw; sw=$(netns sw)
  ip netns add "$sw"
  ip -n "$sw" link add br0 type bridge
  ip -n "$sw" link set br0 up
  local i=0 name
  for name in "$@"; do
    i=$((i + 1))
    [[ "$name" =~ ^[a-z][a-z0-9-]{0,15}$ ]] || die "host name '$name': a lower-case letter, then letters, digits, '-'"
    echo "$name" >>"$state/hosts"
    local ns; ns=$(netns "$name")
    ip netns add "$ns"
    ip link add eth0 netns "$ns" type veth peer name "p$i" netns "$sw"
    ip -n "$sw" link set "p$i" master br0 up
    ip -n "$ns" addr add "10.77.0.$i/24" dev eth0
    ip -n "$ns" link set eth0 up
    ip -n "$ns" link set lo up
    # Its own /dev/shm and /tmp; the kept folders under them mounted back.
    : >"$state/$name.mnt"
    unshare --mount="$state/$name.mnt" --propagation private bash -euc '
      mount -t tmpfs -o mode=1777 "tl-shm" /dev/shm
      mkdir /dev/shm/.keep
      n=0
      for d in "$@"; do
        case "$d" in /tmp/*) ;; *) continue ;; esac
        n=$((n + 1)); mkdir -p "$d" "/dev/shm/.keep/$n"; mount --bind "$d" "/dev/shm/.keep/$n"
      done
      mount -t tmpfs -o mode=1777 "tl-tmp" /tmp
      n=0
      for d in "$@"; do
        case "$d" in /tmp/*) ;; *) continue ;; esac
        n=$((n + 1)); mkdir -p "$d"; mount --move "/dev/shm/.keep/$n" "$d"
      done
      rmdir /dev/shm/.keep/* /dev/shm/.keep 2>/dev/null || true
    ' hosts "${keep[@]}"
    echo "$name 10.77.0.$i"
  done
}

on() {
  need_root
  local name=${1:-}
  [ -n "$name" ] || die "on needs a host name and a command"
  shift
  known "$name"
  [ $# -ge 1 ] || die "on $name needs a command"
  exec nsenter --mount="$state/$name.mnt" --net="/run/netns/$(netns "$name")" --wd="$PWD" -- "$@"
}

link() {
  need_root
  known "$2"
  ip -n "$(netns "$2")" link set eth0 "$1"
}

down() {
  need_root
  [ -d "$state" ] || return 0
  local name
  for name in $(hosts) sw; do
    local ns; ns=$(netns "$name")
    if [ -e "/run/netns/$ns" ]; then
      # shellcheck disable=SC2046
      kill -9 $(ip netns pids "$ns") 2>/dev/null || true
    fi
  done
  for name in $(hosts) sw; do
    # A namespace goes with its last process; its name goes now.
    ip netns del "$(netns "$name")" 2>/dev/null || true
    if [ -e "$state/$name.mnt" ]; then
      umount "$state/$name.mnt" 2>/dev/null || true
      rm -f "$state/$name.mnt"
    fi
  done
  rm -f "$state/hosts"
  umount "$state" 2>/dev/null || true
  rmdir "$state" 2>/dev/null || true
}

case "$cmd" in
  up) up "$@" ;;
  on) on "$@" ;;
  cut) link down "$@" ;;
  heal) link up "$@" ;;
  down) down ;;
  list) hosts | awk '{ printf "%s 10.77.0.%d\n", $0, NR }' ;;
  help | -h | --help) sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//' ;;
  *) die "unknown command '$cmd' (up, on, cut, heal, list, down, help)" ;;
esac
