"""The backend registry: each backend by name, with the platforms it can drive, what
its address names and which options its factory takes.

    register_backend("ros", dvrk_ros_factory, platforms=("dvrk_psm",),
                     address="ROS master URI, http://HOST:PORT", parse_address=...,
                     options={"arm_name": "arm namespace, e.g. PSM1"}, aliases=("dvrk_ros",))
    backend_info("ros").fits("ur5")      # False
    backends_for("dvrk_psm")             # ["sim", "ros", "udp"] (registration order)
    factory_options("udp", "irep", "10.0.0.2:49200", {"connect_timeout": 1.0})

`connect()` (hw_interfaces.platforms), the command line and the session settings all
read this one table, so a transport registered here (the real ones in
`hw_interfaces.transports`, imported on the first look-up of a name not yet known) is
reachable from `palpate run --backend NAME` with no other change.
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Optional

from .errors import SetupError

BackendFactory = Callable[..., Any]
AddressParser = Callable[[str], dict]


@dataclass(frozen=True)
class BackendInfo:
    """One registered backend.

    `platforms`: the platform names it can drive (None: any). `address`: what its
    address names, for messages and --help ("" = it takes none). `parse_address(text)`
    -> factory keyword options (raises ValueError saying what is wrong). `options`:
    the further factory options -> their meaning (units). `aliases`: other names."""

    name: str
    factory: BackendFactory
    platforms: Optional[tuple[str, ...]] = None
    summary: str = ""
    address: str = ""
    parse_address: Optional[AddressParser] = None
    options: Mapping[str, str] = field(default_factory=dict)
    aliases: tuple[str, ...] = ()

    def fits(self, platform: str) -> bool:
        """True when this backend can drive `platform`."""
        return self.platforms is None or platform in self.platforms


#: name -> BackendInfo, in registration order ("sim" first)
BACKENDS: dict[str, BackendInfo] = {}
_ALIASES: dict[str, str] = {}


def register_backend(name: str, factory: BackendFactory, *,
                     platforms: Optional[tuple[str, ...]] = None, summary: str = "",
                     address: str = "", parse_address: Optional[AddressParser] = None,
                     options: Optional[Mapping[str, str]] = None,
                     aliases: tuple[str, ...] = ()) -> BackendInfo:
    """Make `connect(platform, backend=name)` build its backend with `factory` (see
    BackendInfo for the rest). `factory(adapter_cls, robot, *, clock, scene, tissue,
    seed, q0, **options) -> Backend`."""
    info = BackendInfo(name, factory, None if platforms is None else tuple(platforms), summary,
                       address, parse_address, dict(options or {}), tuple(aliases))
    BACKENDS[name] = info
    for a in info.aliases:
        _ALIASES[a] = name
    return info


def _load_transports() -> None:
    import hw_interfaces.transports  # noqa: F401  (registers the real transports)


def backend_info(name: str) -> BackendInfo:
    """The registered backend `name` (or one of its aliases); SetupError listing the
    valid names otherwise."""
    if name not in BACKENDS and name not in _ALIASES:
        _load_transports()
    key = _ALIASES.get(name, name)
    if key not in BACKENDS:
        close = difflib.get_close_matches(str(name), list(BACKENDS) + list(_ALIASES), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise SetupError(f"unknown backend {name!r}{hint}; valid backends: {', '.join(BACKENDS)} "
                         "(or pass a Backend instance)")
    return BACKENDS[key]


def backends_for(platform: str) -> list[str]:
    """Names of the registered backends that can drive `platform`."""
    _load_transports()
    return [n for n, b in BACKENDS.items() if b.fits(platform)]


def check_fits(info: BackendInfo, platform: str) -> None:
    """SetupError when backend `info` cannot drive `platform`, naming those that can."""
    if not info.fits(platform):
        raise SetupError(f"backend {info.name!r} drives {', '.join(info.platforms or ())} only, not "
                         f"{platform!r}; for {platform} use one of: {', '.join(backends_for(platform))}")


def factory_options(name: str, platform: str, address: Optional[str] = None,
                    options: Optional[Mapping[str, Any]] = None) -> dict:
    """The factory's keyword options for backend `name` on `platform`, from an address
    (see BackendInfo.address) and further `options`; SetupError naming what is wrong
    (a backend that does not fit the platform, an address it does not take or cannot
    parse, an unknown option)."""
    info = backend_info(name)
    check_fits(info, platform)
    out: dict = {}
    if address is not None:
        if info.parse_address is None:
            raise SetupError(f"backend {info.name!r} takes no address (got {address!r})")
        try:
            out.update(info.parse_address(str(address)))
        except ValueError as e:
            raise SetupError(f"backend {info.name!r}: address {address!r}: {e}; expected "
                             f"{info.address}") from None
    for k, v in (options or {}).items():
        if k not in info.options:
            close = difflib.get_close_matches(str(k), list(info.options), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            valid = ", ".join(info.options) or "none"
            raise SetupError(f"backend {info.name!r} has no option {k!r}{hint}; its options: {valid}")
        out[k] = v
    return out


def host_port(text: str, default_port: Optional[int]) -> tuple[str, int]:
    """(host, port) from "HOST" or "HOST:PORT" (a port 1-65535); ValueError otherwise."""
    host, sep, port = text.strip().rpartition(":")
    if not sep:
        host, port = port, ""
    if not host or any(c.isspace() for c in host) or "/" in host:
        raise ValueError("no host name or IP address")
    if not port:
        if default_port is None:
            raise ValueError("no port")
        return host, int(default_port)
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"port {port!r} is not a number in 1-65535")
    return host, int(port)
