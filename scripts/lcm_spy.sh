#!/usr/bin/env bash
# SPDX-License-Identifier: BSD-3-Clause
# lcm-spy with ballchain's message types, so BALLCHAIN_RAW, _SHAPE, _STATUS
# and _TRUTH show decoded fields. Builds the jar of Java types if needed
# (needs javac; cmake target ballchain_lcmtypes_jar).
#   scripts/lcm_spy.sh [--lcm-url URL]          (other arguments go to lcm-spy)
# Debian's lcm-spy needs libjchart2d-java; on Java >= 9 its -Xincgc flag is
# fatal unless JDK_JAVA_OPTIONS=-XX:+IgnoreUnrecognizedVMOptions (set here).
# Set BALLCHAIN_BUILD_DIR to use another build tree (default build/release).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="${BALLCHAIN_BUILD_DIR:-$root/build/release}"
jar="$build/src/lcm/gen/ballchain_lcmtypes.jar"
if [ ! -f "$jar" ]; then
  [ -d "$build" ] || cmake --preset release -S "$root" >/dev/null
  cmake --build "$build" --target ballchain_lcmtypes_jar >/dev/null ||
    { echo "lcm_spy.sh: cannot build the jar of types (needs javac: apt-get install default-jdk-headless)" >&2; exit 1; }
fi
lcm_jar=/usr/share/java/lcm.jar
chart_jar=/usr/share/java/jchart2d.jar
for f in "$lcm_jar" "$chart_jar" "$jar"; do
  if [ ! -f "$f" ]; then
    echo "lcm_spy.sh: $f is missing (apt-get install liblcm-java libjchart2d-java default-jdk-headless)" >&2
    exit 1
  fi
done
export JDK_JAVA_OPTIONS="${JDK_JAVA_OPTIONS:-} -XX:+IgnoreUnrecognizedVMOptions"
# lcm-spy finds types by scanning the class path: the jar must be on it
# (Debian's /usr/bin/lcm-spy sets its own -cp, so call java directly).
exec java -server -Djava.net.preferIPv4Stack=true -Xmx256m -ea \
  -cp "$lcm_jar:$chart_jar:$jar" lcm.spy.Spy "$@"
