"""Set up real TORCS for pernn, idempotently: ``python -m pernn.torcs.install`` (``make torcs``).

Steps (each is skipped when its result is already there and up to date):

1. check the Debian packages (``torcs``, ``libplib-dev``, ``g++``, ``make``, ``xz-utils``; the
   ``system`` make target installs them with apt);
2. the TORCS 1.3.7 headers, which no Debian binary package ships: add a ``deb-src`` entry for
   bookworm, ``apt-get source --download-only torcs=<installed version>``, extract only the
   headers the robot needs and cache them in ``<local_dir>/include`` (the 394 MB tarball is
   deleted afterwards; a stamp records the version);
3. build the bridge robot ``pernnbot.so`` from ``torcs/robot`` (its Makefile tracks changes);
4. the project-local TORCS directories: ``<local_dir>/lib`` (the ``-L`` dir: symlinks to the
   stock modules and drivers plus our robot) and ``<local_dir>/home`` (the ``-l`` user dir
   template, made by Debian's ``setup_linux.sh``; each episode runs in a fresh copy of it).

Nothing is written under /usr (apt aside); the only file outside the project is the apt
source entry ``/etc/apt/sources.list.d/pernn-torcs-src.sources``.
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import subprocess
import sys
import tarfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from pernn.errors import SimulatorError
from pernn.torcs.config import TorcsConfig, load_torcs_config

log = logging.getLogger(__name__)

ROBOT_NAME = "pernnbot"
ROBOT_SOURCE_DIR = Path(__file__).resolve().parents[3] / "torcs" / "robot"
"""``torcs/robot`` in the repository (the package is installed editable from ``src``)."""

REQUIRED_PACKAGES = ("torcs", "libplib-dev", "g++", "make", "xz-utils", "dpkg-dev")
SRC_ENTRY = Path("/etc/apt/sources.list.d/pernn-torcs-src.sources")
SRC_ENTRY_TEXT = """\
# Added by pernn (python -m pernn.torcs.install): source packages, for the TORCS headers.
Types: deb-src
URIs: http://deb.debian.org/debian
Suites: bookworm
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
"""

# The headers the robot includes, as paths inside the source tree -> path under include/.
# track.h includes <tmath/linalg_t.h>, hence the tmath/ folder for src/libs/math.
HEADERS: dict[str, str] = {
    "src/interfaces/car.h": "car.h",
    "src/interfaces/graphic.h": "graphic.h",
    "src/interfaces/playerpref.h": "playerpref.h",
    "src/interfaces/raceman.h": "raceman.h",
    "src/interfaces/replay.h": "replay.h",
    "src/interfaces/robot.h": "robot.h",
    "src/interfaces/simu.h": "simu.h",
    "src/interfaces/telemetry.h": "telemetry.h",
    "src/interfaces/track.h": "track.h",
    "src/libs/tgf/tgf.h": "tgf.h",
    "src/linux/osspec.h": "osspec.h",
    "src/libs/robottools/robottools.h": "robottools.h",
    "src/libs/math/linalg_t.h": "tmath/linalg_t.h",
    "src/libs/math/straight2_t.h": "tmath/straight2_t.h",
    "src/libs/math/v2_t.h": "tmath/v2_t.h",
    "src/libs/math/v3_t.h": "tmath/v3_t.h",
    "src/libs/math/v4_t.h": "tmath/v4_t.h",
}
# Headers the robot cannot compile without (the others come along for completeness).
ESSENTIAL_HEADERS = ("car.h", "track.h", "raceman.h", "robot.h", "tgf.h", "robottools.h")


@dataclass(frozen=True)
class Layout:
    """The project-local TORCS folders under ``local_dir`` (all gitignored)."""

    root: Path

    @property
    def cache(self) -> Path:  # downloads (deleted after use) and stamps
        return self.root / "cache"

    @property
    def include(self) -> Path:  # extracted TORCS headers
        return self.root / "include"

    @property
    def header_stamp(self) -> Path:
        return self.include / ".source-version"

    @property
    def build(self) -> Path:  # robot objects and the .so
        return self.root / "build"

    @property
    def robot_so(self) -> Path:
        return self.build / f"{ROBOT_NAME}.so"

    @property
    def lib(self) -> Path:  # torcs-bin -L
        return self.root / "lib"

    @property
    def home(self) -> Path:  # torcs-bin -l template (copied per episode)
        return self.root / "home"

    @property
    def home_stamp(self) -> Path:
        return self.home / ".pernn-home"


# ------------------------------------------------------------------------------------ checks


def _run(
    cmd: Sequence[str], *, cwd: Path | None = None, sudo: bool = False, stdin: str | None = None
) -> str:
    """Run a command, return its stdout; a failure raises SimulatorError with its stderr."""
    full = [*(_sudo_prefix() if sudo else []), *cmd]
    log.debug("run: %s", " ".join(full))
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive", LC_ALL="C")
    try:
        proc = subprocess.run(
            full, cwd=cwd, env=env, input=stdin, capture_output=True, text=True, check=False
        )
    except FileNotFoundError:
        raise SimulatorError(f"command not found: {full[0]}") from None
    if proc.returncode != 0:
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-15:])
        raise SimulatorError(f"`{' '.join(full)}` failed (exit {proc.returncode}):\n{tail}")
    return proc.stdout


def _sudo_prefix() -> list[str]:
    if os.geteuid() == 0:
        return []
    if (
        shutil.which("sudo")
        and subprocess.run(["sudo", "-n", "true"], check=False).returncode == 0
    ):
        return ["sudo", "-n"]
    raise SimulatorError(
        "root is needed for apt (to add a deb-src entry and download the TORCS source package); "
        "run `make torcs` as root or with password-less sudo"
    )


def installed_version(package: str) -> str | None:
    """The installed version of a Debian package, None when it is not installed."""
    if shutil.which("dpkg-query") is None:
        return None
    proc = subprocess.run(
        ["dpkg-query", "-W", "-f=${Status}|${Version}|${source:Version}", package],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0 or "install ok installed" not in proc.stdout:
        return None
    return proc.stdout.split("|", 1)[1]


def check_packages() -> str:
    """Fail clearly when a needed Debian package is missing; return the torcs source version."""
    if shutil.which("dpkg-query") is None or shutil.which("apt-get") is None:
        raise SimulatorError(
            "apt/dpkg not found: pernn's TORCS set-up needs Debian (bookworm) packages "
            f"{', '.join(REQUIRED_PACKAGES)}"
        )
    missing = [p for p in REQUIRED_PACKAGES if installed_version(p) is None]
    if missing:
        raise SimulatorError(
            f"Debian packages not installed: {', '.join(missing)}; run `make system` "
            f"(or as root: apt-get install -y {' '.join(missing)})"
        )
    version = installed_version("torcs")
    assert version is not None
    _, source_version = version.split("|")
    return source_version


def check_system(cfg: TorcsConfig) -> None:
    """The simulator binary and data exist (used before every episode)."""
    sysp = cfg.system
    if not sysp.torcs_bin.exists():
        raise SimulatorError(
            f"TORCS is not installed: {sysp.torcs_bin} not found; run `make setup` "
            "(apt-get install torcs, then python -m pernn.torcs.install)"
        )
    for p in (sysp.data_dir / "tracks", sysp.lib_dir / "modules", sysp.lib_dir / "drivers"):
        if not p.is_dir():
            raise SimulatorError(f"TORCS installation incomplete: {p} is missing")


def check_installed(cfg: TorcsConfig) -> Layout:
    """The simulator and our robot are installed; else a SimulatorError saying what to run."""
    check_system(cfg)
    lay = Layout(cfg.local_dir)
    so = lay.lib / "drivers" / ROBOT_NAME / f"{ROBOT_NAME}.so"
    if not so.exists() or not lay.home_stamp.exists():
        raise SimulatorError(
            f"the pernn TORCS robot is not installed under {lay.root}; run `make torcs` "
            "(python -m pernn.torcs.install)"
        )
    if ROBOT_SOURCE_DIR.is_dir():
        built = so.stat().st_mtime
        stale = [
            p.name
            for p in ROBOT_SOURCE_DIR.iterdir()
            if (p.suffix in (".cpp", ".h") or p.name == "Makefile") and p.stat().st_mtime > built
        ]
        if stale:
            raise SimulatorError(
                f"the robot {so} is older than its sources ({', '.join(sorted(stale))}); "
                "run `make torcs`"
            )
    return lay


# ----------------------------------------------------------------------------------- headers


def ensure_headers(lay: Layout, source_version: str, keep_source: bool = False) -> bool:
    """Extract the TORCS headers into ``lay.include``; False when they were already there."""
    if _headers_ok(lay, source_version):
        log.info("TORCS %s headers present in %s", source_version, lay.include)
        return False
    tarball = _find_orig_tarball(lay.cache, source_version)
    if tarball is None:
        _ensure_deb_src()
        lay.cache.mkdir(parents=True, exist_ok=True)
        log.info("downloading the torcs %s source package (about 400 MB)", source_version)
        _run(["apt-get", "source", "--download-only", f"torcs={source_version}"], cwd=lay.cache)
        tarball = _find_orig_tarball(lay.cache, source_version)
        if tarball is None:
            raise SimulatorError(
                f"apt-get source torcs={source_version} did not produce a *.orig.tar.* in "
                f"{lay.cache}"
            )
    log.info("extracting %d headers from %s (about 20 s)", len(HEADERS), tarball.name)
    _extract_headers(tarball, lay.include)
    lay.header_stamp.write_text(source_version + "\n")
    if not keep_source:
        for f in lay.cache.glob("torcs_*"):
            f.unlink()
    return True


def _headers_ok(lay: Layout, source_version: str) -> bool:
    if not lay.header_stamp.exists():
        return False
    if lay.header_stamp.read_text().strip() != source_version:
        return False
    return all((lay.include / dst).exists() for dst in HEADERS.values())


def _find_orig_tarball(cache: Path, source_version: str) -> Path | None:
    upstream = source_version.split(":")[-1].rsplit("-", 1)[0]  # 1.3.7+dfsg-5 -> 1.3.7+dfsg
    hits = sorted(cache.glob(f"torcs_{upstream}.orig.tar.*")) if cache.exists() else []
    return hits[0] if hits else None


def _ensure_deb_src() -> None:
    """Make ``apt-get source torcs`` possible: a deb-src entry plus an index update."""
    probe = subprocess.run(
        ["apt-cache", "showsrc", "torcs"], capture_output=True, text=True, check=False
    )
    if probe.returncode == 0 and "Package: torcs" in probe.stdout:
        return
    if not SRC_ENTRY.exists():
        log.info("adding %s", SRC_ENTRY)
        if os.geteuid() == 0:
            SRC_ENTRY.write_text(SRC_ENTRY_TEXT)
        else:
            _run(["tee", str(SRC_ENTRY)], sudo=True, stdin=SRC_ENTRY_TEXT)  # pragma: no cover
    log.info("apt-get update (source indexes)")
    _run(["apt-get", "update", "-qq"], sudo=True)
    probe = subprocess.run(
        ["apt-cache", "showsrc", "torcs"], capture_output=True, text=True, check=False
    )
    if "Package: torcs" not in probe.stdout:
        raise SimulatorError(
            f"apt knows no source package 'torcs' even with {SRC_ENTRY}; check network access "
            "to deb.debian.org and `apt-get update`"
        )


def _extract_headers(tarball: Path, include: Path) -> None:
    """Stream through the tarball once, writing only the wanted headers (flattened)."""
    tmp = include.with_name(include.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    found: set[str] = set()
    with tarfile.open(tarball, "r:*") as tar:
        for member in tar:
            if not member.isfile():
                continue
            rel = member.name.split("/", 1)[-1]  # drop the torcs-1.3.7/ prefix
            dst = HEADERS.get(rel)
            if dst is None:
                continue
            src = tar.extractfile(member)
            assert src is not None
            out = tmp / dst
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(src.read())
            found.add(dst)
            if len(found) == len(HEADERS):
                break
    missing = sorted(set(HEADERS.values()) - found)
    essential = [h for h in missing if h in ESSENTIAL_HEADERS]
    if essential:
        raise SimulatorError(f"{tarball}: header(s) {essential} not found in the source package")
    if missing:
        log.warning("headers not in the source package (not needed): %s", missing)
    if include.exists():
        shutil.rmtree(include)
    os.replace(tmp, include)


# ------------------------------------------------------------------------------------- robot


def build_robot(cfg: TorcsConfig, lay: Layout) -> None:
    """``make -C torcs/robot``: a no-op when pernnbot.so is newer than its sources."""
    if not ROBOT_SOURCE_DIR.is_dir():
        raise SimulatorError(f"robot sources not found: {ROBOT_SOURCE_DIR}")
    missing = [h for h in ESSENTIAL_HEADERS if not (lay.include / h).exists()]
    if missing:
        raise SimulatorError(f"TORCS headers missing in {lay.include}: {missing}")
    out = _run(
        [
            "make",
            "-C",
            str(ROBOT_SOURCE_DIR),
            f"BUILD={lay.build}",
            f"TORCS_INC={lay.include}",
            f"TORCS_LIB={cfg.system.lib_dir / 'lib'}",
        ]
    )
    for line in out.splitlines():
        if line.strip() and "Nothing to be done" not in line and "Entering" not in line:
            log.debug("make: %s", line)
    if not lay.robot_so.exists():
        raise SimulatorError(f"robot build produced no {lay.robot_so}")


# -------------------------------------------------------------------------------- local dirs


def ensure_lib_dir(cfg: TorcsConfig, lay: Layout) -> None:
    """``lib/modules`` and ``lib/drivers/<stock>`` link to the system; ``lib/drivers/pernnbot``
    holds our robot. Every driver in a race needs an entry here, or TORCS silently skips it."""
    sys_lib = cfg.system.lib_dir
    drivers = lay.lib / "drivers"
    drivers.mkdir(parents=True, exist_ok=True)
    _symlink(sys_lib / "modules", lay.lib / "modules")
    for stock in sorted((sys_lib / "drivers").iterdir()):
        if stock.is_dir() and stock.name != ROBOT_NAME:
            _symlink(stock, drivers / stock.name)
    robot_dir = drivers / ROBOT_NAME
    robot_dir.mkdir(exist_ok=True)
    _symlink(lay.robot_so, robot_dir / f"{ROBOT_NAME}.so")


def _symlink(target: Path, link: Path) -> None:
    if link.is_symlink() and link.readlink() == target:
        return
    if link.is_symlink() or link.is_file():
        link.unlink()
    elif link.exists():
        shutil.rmtree(link)
    link.symlink_to(target)


def ensure_home(cfg: TorcsConfig, lay: Layout) -> None:
    """The user-dir template: what Debian's wrapper would create in ~/.torcs."""
    setup = cfg.system.lib_dir / "setup_linux.sh"
    if lay.home_stamp.exists() and lay.home_stamp.read_text() == str(setup.stat().st_mtime):
        return
    if not setup.exists():
        raise SimulatorError(f"{setup} not found (part of the torcs package)")
    tmp = lay.home.with_name("home.tmp")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    _run(["bash", str(setup), str(tmp)], cwd=cfg.system.data_dir)
    (tmp / "drivers" / ROBOT_NAME).mkdir(parents=True, exist_ok=True)
    (tmp / ".pernn-home").write_text(str(setup.stat().st_mtime))
    if lay.home.exists():
        shutil.rmtree(lay.home)
    os.replace(tmp, lay.home)


# -------------------------------------------------------------------------------------- main


def install(cfg: TorcsConfig, *, keep_source: bool = False) -> Layout:
    """Run every step; fast when everything is already in place."""
    source_version = check_packages()
    check_system(cfg)
    lay = Layout(cfg.local_dir)
    lay.root.mkdir(parents=True, exist_ok=True)
    ensure_headers(lay, source_version, keep_source=keep_source)
    build_robot(cfg, lay)
    ensure_lib_dir(cfg, lay)
    ensure_home(cfg, lay)
    log.info("TORCS ready: robot %s, lib dir %s, user dir %s", lay.robot_so, lay.lib, lay.home)
    return lay


def main(argv: Sequence[str] | None = None) -> int:
    from pernn.logs import setup_logging

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--keep-source", action="store_true", help="keep the source tarball")
    args = parser.parse_args(argv)
    setup_logging()
    try:
        install(load_torcs_config(), keep_source=args.keep_source)
    except SimulatorError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
