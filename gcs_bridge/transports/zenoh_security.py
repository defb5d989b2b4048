"""The zenoh router's security configuration for a gcs-bridge fleet, with zenoh's own mechanisms only:
TLS links (optionally mutual TLS), user/password authentication and access control (docs/zenoh.md,
"Security"). Builds the JSON5 document; writes nothing and opens nothing.

Roles (each a zenoh username; with mutual TLS also the certificate common name, both must match):

- a *bridge* ``bridge-<vehicle>`` publishes ``gcs_bridge/<vehicle>/{state,...,status}``, answers
  ``gcs_bridge/<vehicle>/config`` and receives ``gcs_bridge/<vehicle>/cmd/**``; nothing of another vehicle;
- a *controller* may put on ``gcs_bridge/<vehicle>/cmd/**`` of the vehicles it is named for, and reads
  like a dashboard;
- a *dashboard* may only subscribe to and query ``gcs_bridge/**`` (and read ``sim_vehicle/**``);
- anyone else: no session (the router refuses unknown users), and ``default_permission: deny``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from protocols import zenoh_schema as zs

ALL_VEHICLES = "*"
_READ_KEYS = (f"{zs.BRIDGE_ROOT}/**", f"{zs.SIM_ROOT}/**")


def bridge_user(vehicle: str) -> str:
    """The username (and certificate common name) of the bridge of ``vehicle``."""
    return f"bridge-{zs.check_vehicle_name(vehicle)}"


@dataclass(frozen=True)
class FleetRoles:
    """Who may do what. ``controllers``: name -> the vehicles it may command (``("*",)`` = all)."""

    vehicles: tuple[str, ...]
    controllers: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    dashboards: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for vehicle in self.vehicles:
            zs.check_vehicle_name(vehicle)
        for name, allowed in self.controllers.items():
            for vehicle in allowed:
                if vehicle != ALL_VEHICLES and vehicle not in self.vehicles:
                    raise zs.SchemaError(f"controller {name!r} is named for vehicle {vehicle!r}, "
                                         "which is not in the fleet")

    def users(self) -> tuple[str, ...]:
        return (*(bridge_user(v) for v in self.vehicles), *self.controllers, *self.dashboards)


def _rule(rule_id: str, messages: Sequence[str], keys: Sequence[str], flows: Sequence[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "allow", "messages": list(messages), "flows": list(flows),
            "key_exprs": list(keys)}


def access_control(roles: FleetRoles, mutual_tls: bool = False) -> dict[str, Any]:
    """The router's ``access_control`` section. Rules are seen from the router: *ingress* is what a
    client sends to it, *egress* what it forwards to a client."""
    rules: list[dict[str, Any]] = [
        # declarations only say that an entity exists; every member of the fleet learns them, so
        # publishers know their subscribers (write-side filtering) and queriers their queryables
        _rule("learn-declarations", ["declare_subscriber", "declare_queryable"], ["**"], ["egress"]),
        _rule("read", ["declare_subscriber", "query"], _READ_KEYS, ["ingress"]),
        _rule("receive", ["put", "reply"], _READ_KEYS, ["egress"]),
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def subject(subject_id: str, names: Sequence[str]) -> str:
        entry: dict[str, Any] = {"id": subject_id, "usernames": list(names)}
        if mutual_tls:
            entry["cert_common_names"] = list(names)
        subjects.append(entry)
        return subject_id

    everyone = [subject(f"user {name}", [name]) for name in roles.users()]
    policies.append({"id": "everyone learns declarations", "rules": ["learn-declarations"],
                     "subjects": everyone})
    readers = [f"user {name}" for name in (*roles.controllers, *roles.dashboards)]
    if readers:
        policies.append({"id": "controllers and dashboards read", "rules": ["read", "receive"],
                         "subjects": readers})
    for vehicle in roles.vehicles:
        own = [f"{zs.BRIDGE_ROOT}/{vehicle}/{topic}" for topic in zs.BRIDGE_TOPICS]
        config = f"{zs.BRIDGE_ROOT}/{vehicle}/{zs.CONFIG_TOPIC}"
        cmd = f"{zs.BRIDGE_ROOT}/{vehicle}/cmd/**"
        rules += [
            _rule(f"{vehicle} publishes", ["put"], own, ["ingress"]),
            _rule(f"{vehicle} serves config", ["declare_queryable", "reply"], [config], ["ingress"]),
            _rule(f"{vehicle} takes commands", ["declare_subscriber"], [cmd], ["ingress"]),
            _rule(f"{vehicle} receives", ["put", "query"], [cmd, config], ["egress"]),
            _rule(f"{vehicle} commanded", ["put"], [cmd], ["ingress"]),
        ]
        policies.append({"id": f"bridge of {vehicle}", "subjects": [f"user {bridge_user(vehicle)}"],
                         "rules": [f"{vehicle} publishes", f"{vehicle} serves config", f"{vehicle} takes commands",
                                   f"{vehicle} receives"]})
        commanders = [f"user {name}" for name, allowed in roles.controllers.items()
                      if ALL_VEHICLES in allowed or vehicle in allowed]
        if commanders:
            policies.append({"id": f"commanders of {vehicle}", "subjects": commanders,
                             "rules": [f"{vehicle} commanded"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def router_security(roles: FleetRoles, *, root_ca: str, certificate: str, private_key: str,
                    user_dictionary: str, mutual_tls: bool = False) -> dict[str, Any]:
    """The security part of a router's configuration (merge it with mode and listen endpoints)."""
    return {
        "transport": {
            "link": {"tls": {"root_ca_certificate": root_ca, "listen_certificate": certificate,
                             "listen_private_key": private_key, "enable_mtls": mutual_tls}},
            "auth": {"usrpwd": {"dictionary_file": user_dictionary}},
        },
        "access_control": access_control(roles, mutual_tls),
    }


__all__ = ["ALL_VEHICLES", "FleetRoles", "access_control", "bridge_user", "router_security"]
