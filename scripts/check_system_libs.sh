#!/usr/bin/env bash
# MuJoCo renders headless through EGL (Mesa's software GL). Install the Debian packages when they are
# missing and we may (root with apt); otherwise say which packages are needed.
set -u
if ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' && ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then
	exit 0
fi
pkgs="libegl1 libegl-mesa0 libgl1-mesa-dri"
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
	echo "Installing EGL for headless MuJoCo rendering: $pkgs"
	(apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $pkgs) >/dev/null || {
		echo "apt-get install $pkgs failed; install them by hand"; exit 1; }
else
	echo "warning: headless rendering needs the Debian packages $pkgs (sudo apt-get install $pkgs)" >&2
fi
