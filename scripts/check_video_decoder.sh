#!/usr/bin/env bash
# LeRobot decodes a dataset's video with torchcodec, its default decoder, when torchcodec loads, and with
# PyAV otherwise. Both give the same frames here, and torchcodec makes a lerobot-train step of the quick
# presets about 1.1x faster (docs/speed.md). torchcodec needs the system's FFmpeg libraries: install
# Debian's when they are missing and we may (root with apt). Where it still cannot load, uninstall it, so
# that LeRobot falls back to PyAV after one warning instead of printing a traceback on every dataset load.
set -u
py=$1
loads() { "$py" -c "import torchcodec.decoders" >/dev/null 2>&1; }

"$py" -c "import importlib.util, sys; sys.exit(importlib.util.find_spec('torchcodec') is None)" || exit 0
loads && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
	echo "Installing FFmpeg's libraries for torchcodec, LeRobot's video decoder: ffmpeg"
	log=$( (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends ffmpeg) 2>&1) \
		|| echo "apt-get install ffmpeg failed: $log" >&2
	loads && exit 0
fi
echo "warning: torchcodec cannot load (it needs FFmpeg 4-8: sudo apt-get install ffmpeg, then rm .venv/.installed-stamp && make setup);" \
	"uninstalling it, so LeRobot decodes video with PyAV, which is slower" >&2
"$py" -m pip uninstall --quiet --yes torchcodec
