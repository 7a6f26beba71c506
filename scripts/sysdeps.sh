#!/bin/sh
# Install the Debian packages that the hardware-emulation tests use, where they are missing.
# As root (CI) they are installed with apt-get; otherwise the missing ones are listed and the
# tests that need them skip with a reason (or fail, when ACC_BENCH_REQUIRE_ALL=1 as in CI).
set -u
need=""
command -v jackd >/dev/null 2>&1 || need="$need jackd2"
[ -e /usr/lib/x86_64-linux-gnu/libportaudio.so.2 ] || [ -e /usr/lib/aarch64-linux-gnu/libportaudio.so.2 ] || need="$need libportaudio2"
command -v chromium >/dev/null 2>&1 || need="$need chromium"
# the exported C controller (acc-bench export --format c) is compiled and replayed by the tests
command -v cc >/dev/null 2>&1 || need="$need gcc libc6-dev"
command -v make >/dev/null 2>&1 || need="$need make"
[ -z "$need" ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "sysdeps: installing$need"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null && apt-get install -y -qq --no-install-recommends $need >/dev/null \
        || echo "sysdeps: apt-get failed for$need"
else
    echo "sysdeps: missing$need (not root: the tests that need them will skip)"
fi
exit 0
