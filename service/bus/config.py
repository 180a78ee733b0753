"""Configuration of the Zenoh bus: session, key namespace and wire formats.

The defaults keep every byte on the machine: a client that connects only to
``tcp/127.0.0.1:7447`` (a router: ``aural-servo router``, zenohd, rmw_zenohd or
zenoh-bridge-ros2dds), with multicast and gossip scouting off. Without gossip, peers only talk
over direct links (one listens, the other connects): a router does not relay between peers
here, it does relay between clients.
"""

from __future__ import annotations

import enum
import ipaddress
import re
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream|unixpipe|serial)/\S+$")
# the address of an IP locator, its '?metadata' and '#config' suffixes removed, is host:port:
# a name or an IPv4 address, or an IPv6 one, bracketed or not ('[::1]:7447', '::1:7447', as
# Zenoh splits at the last colon)
_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic")
_HOST_PORT = re.compile(r"^(?:\[(?P<v6>[^\]]+)\]|(?P<host>[^\s/\[\]]+)):(?P<port>[0-9]{1,5})$")
_CHUNK = re.compile(r"^[A-Za-z0-9_\-.]+$")


class SessionMode(enum.Enum):
    """Zenoh session role."""

    PEER = "peer"
    CLIENT = "client"
    ROUTER = "router"


class TwistType(enum.Enum):
    """ROS 2 message type carried on the twist key."""

    TWIST = "twist"  # geometry_msgs/msg/Twist (zenoh-bridge-ros2dds to a plain /cmd_vel)
    TWIST_STAMPED = "twist_stamped"  # geometry_msgs/msg/TwistStamped (Jazzy+ controllers)


class RosTransport(enum.Enum):
    """How ROS 2 nodes see our topics.

    BRIDGE: key ``<ns>/cmd_vel``, CDR payload, no attachment (zenoh-bridge-ros2dds forwards it).
    RMW_ZENOH: key ``<domain>/<ns>/cmd_vel/<dds type>/<type hash>`` with the 33-byte attachment
    that rmw_zenoh_cpp requires (releases 0.1.2+ Humble, 0.2.4+ Jazzy, 0.6.0+ Kilted/Rolling).
    """

    BRIDGE = "bridge"
    RMW_ZENOH = "rmw_zenoh"


class TypeHashStyle(enum.Enum):
    """Type-hash chunk of rmw_zenoh key expressions."""

    RIHS01 = "rihs01"  # Jazzy, Kilted, Rolling: RIHS01_<sha256>
    NOT_SUPPORTED = "not_supported"  # Humble: the literal TypeHashNotSupported


class StampSource(enum.Enum):
    """What goes into header.stamp of stamped messages (TwistStamped, Odometry, PoseStamped)."""

    WALL_CLOCK = "wall_clock"  # time.time_ns(): right when both clocks are synchronised
    ZERO = "zero"  # 0: diff_drive_controller then stamps on receipt (no latency check)


def _is_host(match: re.Match[str]) -> bool:
    """Whether the host of a ``_HOST_PORT`` match is a name, an IPv4 or an IPv6 address."""
    host = match["v6"] if match["v6"] is not None else match["host"]
    if match["v6"] is None and ":" not in host:
        return True  # a name or an IPv4 address: the system resolves it
    try:
        ipaddress.IPv6Address(host)  # with its '%scope', if any
    except ValueError:
        return False
    return True


def _check_ip_endpoint(endpoint: str, *, listen: bool) -> None:
    """ValueError unless a tcp/udp/tls/quic ``endpoint`` has a host and a port in 1..65535
    (0 too for a listen endpoint: the system then picks a free port, as Zenoh does)."""
    protocol, address = endpoint.split("/", 1)
    if protocol not in _IP_PROTOCOLS:
        return
    address = re.split(r"[?#]", address, maxsplit=1)[0]
    lowest = 0 if listen else 1
    match = _HOST_PORT.match(address)
    if match is None or not lowest <= int(match["port"]) <= 65535 or not _is_host(match):
        raise ValueError(
            f"not a Zenoh endpoint ({protocol}/host:port with a port in {lowest}..65535, e.g. "
            f"'{protocol}/127.0.0.1:7447' or '{protocol}/[::1]:7447'): {endpoint!r}"
        )


class BusConfig(BaseModel):
    """Zenoh session and wire formats of aural-servo (one per process)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    mode: SessionMode | None = Field(
        default=None,
        description="Zenoh session mode (peer/client/router); None: the value of "
        "zenoh_config_file, or client without a file. Unitless.",
    )
    listen: tuple[str, ...] | None = Field(
        default=None,
        description="Zenoh endpoints to listen on, e.g. 'tcp/127.0.0.1:7447'; None: from "
        "zenoh_config_file, or none without a file (a router defaults to tcp/127.0.0.1:7447).",
    )
    connect: tuple[str, ...] | None = Field(
        default=None,
        description="Zenoh endpoints to connect to; None: from zenoh_config_file, or "
        f"['{DEFAULT_ROUTER_ENDPOINT}'] for a peer/client without a file, none for a router.",
    )
    connect_timeout_s: float | None = Field(
        default=None,
        gt=0,
        description="How long opening a session waits for its connect endpoints [s]; None: "
        "forever (a client then starts before its router and waits for it).",
    )
    zenoh_config_file: Path | None = Field(
        default=None,
        description="Optional Zenoh JSON5 configuration file, read first; the fields of this "
        "model override it. Path on disk.",
    )
    multicast_scouting: bool = Field(
        default=False,
        description="Enable Zenoh multicast scouting (224.0.0.224:7446); off by default, always "
        "applied over the file. Boolean.",
    )
    gossip_scouting: bool = Field(
        default=False,
        description="Enable Zenoh gossip scouting; off by default, always applied over the "
        "file. Boolean.",
    )
    namespace: str = Field(
        default="robot",
        description="Key prefix: keys are '<namespace>/cmd_vel', ... ('' for none); '/'-separated "
        "chunks of [A-Za-z0-9_-.]. Equals the ROS namespace without its leading '/'.",
    )
    twist_type: TwistType = Field(
        default=TwistType.TWIST,
        description="ROS 2 type of the twist: geometry_msgs/msg/Twist or TwistStamped. Unitless.",
    )
    ros_transport: RosTransport = Field(
        default=RosTransport.BRIDGE,
        description="Key layout for ROS 2 (bridge: '<ns>/cmd_vel'; rmw_zenoh: rmw_zenoh_cpp key "
        "expression and attachment). Unitless.",
    )
    ros_domain_id: int = Field(
        default=0,
        ge=0,
        le=232,
        description="ROS_DOMAIN_ID, first chunk of rmw_zenoh key expressions. Integer.",
    )
    type_hash: TypeHashStyle = Field(
        default=TypeHashStyle.RIHS01,
        description="Type-hash chunk of rmw_zenoh keys: RIHS01 (Jazzy+) or TypeHashNotSupported "
        "(Humble). Unitless.",
    )
    stamp_source: StampSource = Field(
        default=StampSource.WALL_CLOCK,
        description="header.stamp of stamped messages: wall clock [ns since UNIX epoch] or 0.",
    )
    base_frame_id: str = Field(
        default="base_link",
        description="frame_id of TwistStamped and child_frame_id of Odometry (REP 105).",
    )
    odom_frame_id: str = Field(
        default="odom",
        description="frame_id of Odometry and PoseStamped (the world frame of the simulated base).",
    )

    @field_validator("listen", "connect")
    @classmethod
    def _check_endpoints(
        cls, value: tuple[str, ...] | None, info: ValidationInfo
    ) -> tuple[str, ...] | None:
        for endpoint in value or ():
            if not _ENDPOINT.match(endpoint):
                raise ValueError(f"not a Zenoh endpoint (proto/address): {endpoint!r}")
            _check_ip_endpoint(endpoint, listen=info.field_name == "listen")
        return value

    @field_validator("namespace")
    @classmethod
    def _check_namespace(cls, value: str) -> str:
        value = value.strip("/")
        if value and not all(_CHUNK.match(c) for c in value.split("/")):
            raise ValueError(f"namespace must be '/'-separated chunks of [A-Za-z0-9_-.]: {value!r}")
        return value

    @field_validator("base_frame_id", "odom_frame_id")
    @classmethod
    def _check_frame(cls, value: str) -> str:
        if not value or any(c.isspace() for c in value):
            raise ValueError(f"frame id must be non-empty without spaces: {value!r}")
        return value
