#!/usr/bin/env bash
# ./bench setup --cfd: what the OpenFOAM fluid model (slosh_sim.fluid_openfoam) needs.
#   1. Debian's openfoam package (v1912): apt-get update once, apt-get install -y openfoam
#      (--no-install-recommends: the tutorials package is not needed)
#   2. the matching source package (deb-src entry, apt-get source --download-only): the binary
#      package ships neither wmake nor headers
#   3. wmake and the lnInclude header dirs of the libraries the coupling links against
#   4. the coupling function object (tools/cfd/sloshFifoCouple) compiled once with wmake as a
#      regular library into .cfd/lib; cases load it with libs (...), so nothing is compiled per
#      case and it runs as root (OpenFOAM refuses only *dynamic* code, i.e. coded objects, as root)
# Every step is skipped when it is done already: a second call takes a second or two.
# Everything but the Debian packages lives in $SLOSH_CFD_HOME (default .cfd/ in the checkout).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
home="${SLOSH_CFD_HOME:-$root/.cfd}"
mkdir -p "$home"
exec 8>"$home/.setup.lock"; flock 8
say() { echo "setup --cfd: $*"; }
t_all=$(date +%s)
step_start() { t_step=$(date +%s); say "$1"; }
step_done() { say "  done in $(( $(date +%s) - t_step )) s"; }
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else
  echo "setup --cfd: '$*' needs root (no sudo here)" >&2; exit 1; fi; }

src_list=/etc/apt/sources.list.d/slosh-bench-deb-src.sources
need_src_entry=0
if ! grep -rqs '^Types:.*deb-src\|^deb-src ' /etc/apt/sources.list /etc/apt/sources.list.d/; then
  need_src_entry=1
fi
have_of=0; command -v interFoam >/dev/null && have_of=1
version_of() { dpkg-query -W -f='${Version}' openfoam 2>/dev/null || true; }

# 1. + deb-src entry: one apt-get update for both
if [ $have_of = 0 ] || [ $need_src_entry = 1 ]; then
  if [ $need_src_entry = 1 ]; then
    say "adding a deb-src entry for the distribution's main ($src_list)"
    codename=$(. /etc/os-release; echo "$VERSION_CODENAME")
    printf 'Types: deb-src\nURIs: http://deb.debian.org/debian\nSuites: %s\nComponents: main\nSigned-By: /usr/share/keyrings/debian-archive-keyring.gpg\n' \
      "$codename" | as_root tee "$src_list" >/dev/null
  fi
  step_start "apt-get update"
  as_root apt-get update -qq
  step_done
fi
if [ $have_of = 0 ]; then
  step_start "apt-get install -y --no-install-recommends openfoam (Debian's OpenFOAM v1912, 410 MB installed)"
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq --no-install-recommends openfoam >"$home/apt-install.log" 2>&1 \
    || { cat "$home/apt-install.log" >&2; exit 1; }
  step_done
else
  say "openfoam $(version_of) is installed"
fi

# 2. source tree (headers, wmake, etc/) of exactly the installed version
ver=$(version_of); upstream=${ver%-*}                    # 1912.200626
srcdir="$home/OpenFOAM-v$upstream"
if [ ! -f "$srcdir/.extracted" ]; then
  step_start "apt-get source --download-only openfoam=$ver (~45 MB), extracting wmake, etc, src"
  dl="$home/download"; rm -rf "$dl"; mkdir -p "$dl"
  (cd "$dl" && apt-get source -qq --download-only "openfoam=$ver" >"$home/apt-source.log" 2>&1) \
    || { cat "$home/apt-source.log" >&2
         echo "setup --cfd: apt-get source failed (is there a deb-src entry? see $src_list)" >&2; exit 1; }
  orig=$(ls "$dl"/openfoam_*.orig.tar.* | head -n1)
  top=$(set +o pipefail; tar tf "$orig" 2>/dev/null | head -n1 | cut -d/ -f1)
  rm -rf "$srcdir" "$home/$top"
  tar xf "$orig" -C "$home" --wildcards "$top/wmake" "$top/etc" "$top/src" "$top/META-INFO" \
    "$top/bin/foamEtcFile" "$top/bin/tools"
  mv "$home/$top" "$srcdir"
  rm -rf "$dl"
  touch "$srcdir/.extracted"
  step_done
fi

# the source tree's environment with the Debian package's binaries and libraries
foam_env() {
  set +eu
  # shellcheck disable=SC1091
  source "$srcdir/etc/bashrc" >/dev/null 2>&1
  set -eu
  export FOAM_LIBBIN=/usr/lib FOAM_APPBIN=/usr/bin PATH="$srcdir/wmake:$PATH"
  export FOAM_USER_LIBBIN="$home/lib"
}

# 3. wmake and lnInclude
if [ ! -f "$srcdir/.wmake-built" ]; then
  step_start "building wmake (wmkdepend, lemon) and the lnInclude dirs of OpenFOAM, finiteVolume, meshTools, OSspecific"
  foam_env
  (cd "$srcdir/wmake/src" && ./Allmake >"$home/wmake-build.log" 2>&1) \
    || { cat "$home/wmake-build.log" >&2; exit 1; }
  for lib in OpenFOAM finiteVolume meshTools OSspecific/POSIX; do
    (cd "$srcdir/src/$lib" && wmakeLnInclude -u . >/dev/null)
  done
  touch "$srcdir/.wmake-built"
  step_done
fi

# 4. the coupling function object, rebuilt only when its sources change
fo_src="$root/tools/cfd/sloshFifoCouple"
fo_hash=$( (cd "$fo_src" && find . -type f -not -path './Make/linux64*' -print0 | sort -z | xargs -0 sha256sum; echo "$ver") \
  | sha256sum | cut -c1-16)
if [ "$(cat "$home/lib/.sloshFifoCouple" 2>/dev/null)" != "$fo_hash" ] || [ ! -f "$home/lib/libsloshFifoCouple.so" ]; then
  step_start "compiling the coupling function object (tools/cfd/sloshFifoCouple -> $home/lib/libsloshFifoCouple.so)"
  foam_env
  mkdir -p "$home/lib" "$home/build"
  rm -rf "$home/build/sloshFifoCouple"; cp -r "$fo_src" "$home/build/sloshFifoCouple"
  (cd "$home/build/sloshFifoCouple" && wmake libso >"$home/fo-build.log" 2>&1) \
    || { cat "$home/fo-build.log" >&2; exit 1; }
  echo "$fo_hash" > "$home/lib/.sloshFifoCouple"
  step_done
fi

# the environment file the fluid model sources before it starts a solver
cat > "$home/env.sh" <<EOT
# written by tools/setup_cfd.sh: environment for Debian's openfoam $ver (its etc/bashrc is incomplete)
export WM_PROJECT_DIR=/usr/share/openfoam WM_PROJECT=OpenFOAM WM_PROJECT_VERSION=v${upstream%%.*}
export FOAM_LIBBIN=/usr/lib FOAM_APPBIN=/usr/bin FOAM_SIGFPE=true
export SLOSH_CFD_LIB=$home/lib/libsloshFifoCouple.so
EOT
say "ready ($home, $(( $(date +%s) - t_all )) s)"
