#!/bin/sh
# Regenerate tests/data/vdb/ with the real OpenVDB 10 and NanoVDB (Debian bookworm:
# apt-get install python3-openvdb libnanovdb-tools libopenvdb-dev libboost-dev g++).
# Usage: sh scripts/vdb_fixtures.sh [--expected-only | --vec3-only]
# (--expected-only rewrites tests/data/vdb/expected.txt and expected_vec3.txt from the committed
# fixtures and needs python3-openvdb alone; --vec3-only rewrites the Vec3 fixtures alone.)
set -eu
cd "$(dirname "$0")/.."
if [ "${1:-}" = "--expected-only" ]; then
    exec /usr/bin/python3 scripts/vdb_fixtures.py tests/data/vdb --expected-only
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
g++ -std=c++17 -O1 scripts/vdb_recompress.cpp -o "$tmp/vdb_recompress" -lopenvdb -ltbb
/usr/bin/python3 scripts/vdb_fixtures.py tests/data/vdb "$tmp/vdb_recompress" ${1:+"$1"}
ls -l tests/data/vdb
