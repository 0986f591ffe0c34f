#!/usr/bin/env bash
# Warn before a long install that is likely to stop with "No space left on device" half-way.
# Usage: check_disk_space.sh DIR GIGABYTES
set -u
dir=$1
need_gb=$2
free_kb=$(df -Pk "$dir" 2>/dev/null | awk 'NR == 2 {print $4}')
[ -n "$free_kb" ] || exit 0
free_gb=$((free_kb / 1024 / 1024))
# Always said, so that a log of an install that ran out of space shows how much there was.
echo "$free_gb GB free at $(cd "$dir" && pwd) (the install needs about $need_gb GB)"
if [ "$free_gb" -lt "$need_gb" ]; then
	echo "warning: that is less than torch (PyPI's CUDA build), lerobot and mujoco need. Free some space (old" >&2
	echo "         clones, their .venv folders) if pip stops with 'No space left on device'; 'make setup' picks up" >&2
	echo "         where it stopped." >&2
fi
