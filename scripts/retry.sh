#!/usr/bin/env bash
# Runs a network install step up to 3 times (10 s, then 20 s apart), so one dropped connection to
# PyPI, npm or the Debian mirror does not fail a CI run; the last failure names what it installed.
#
#   scripts/retry.sh "LibTorch wheels (pip)" pip download ...
set -uo pipefail

what=$1
shift
for try in 1 2 3; do
    if "$@"; then
        exit 0
    fi
    if [ "$try" -lt 3 ]; then
        echo "retry: installing ${what} failed (try ${try} of 3); retrying in $((try * 10)) s" >&2
        sleep $((try * 10))
    fi
done
echo "retry: installing ${what} failed 3 times; see the output above" >&2
exit 1
