#!/usr/bin/env bash
# Install the UDUNITS-2 C library (Debian's libudunits2-0, with its unit database libudunits2-data)
# that the CF checker of tests/unit/test_cf_conventions.py needs: cfchecker (the test extra) checks
# units through cfunits, which loads libudunits2.so.0 at import. .ci/run calls this.
#
# Idempotent: does nothing when the library is there. Never fails: where apt-get is missing or not
# allowed (not root, no network), it says why and exits 0, and the CF test skips with a reason. Set
# COOLGAS_SKIP_UDUNITS_INSTALL=1 to not even try.
set -u
say() { echo "install-udunits: $*" >&2; }
have_lib() { ldconfig -p 2>/dev/null | grep -q 'libudunits2\.so\.0'; }

if have_lib; then
  say "libudunits2 is there; nothing to do"
  exit 0
fi
if [ "${COOLGAS_SKIP_UDUNITS_INSTALL:-0}" = "1" ]; then
  say "COOLGAS_SKIP_UDUNITS_INSTALL=1: not installing libudunits2; the CF check will skip"
  exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  say "no apt-get on this machine (not Debian/Ubuntu): not installing libudunits2; the CF check will skip"
  exit 0
fi
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    SUDO="sudo -n"
  else
    say "not root and no password-less sudo: cannot apt-get install libudunits2; the CF check will skip"
    exit 0
  fi
fi
export DEBIAN_FRONTEND=noninteractive
if ! $SUDO apt-get update -q >&2; then
  say "apt-get update failed (no network or no package mirror?): the CF check will skip"
  exit 0
fi
if ! $SUDO apt-get install -y -q --no-install-recommends libudunits2-0 libudunits2-data >&2; then
  say "apt-get install libudunits2-0 failed: the CF check will skip"
  exit 0
fi
if have_lib; then
  say "installed libudunits2"
else
  say "apt-get installed libudunits2-0 but the dynamic linker does not find libudunits2.so.0: the CF check will skip"
fi
exit 0
