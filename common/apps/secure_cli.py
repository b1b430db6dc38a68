"""``footstep secure init DIR``: a CA, a certificate per identity and one Zenoh config per identity.

    footstep secure init ./certs --hosts robot-base.lan 10.0.0.5 \\
        --listen tls/0.0.0.0:7447 --connect tls/robot-base.lan:7447
    footstep up --secure ./certs
    footstep plan --zenoh-config ./certs/operator.json5 --goal 3 0 0

See docs/security.md for the identities, what each may do and how to rotate the certificates.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from common.security import acl, certs, zenoh_configs


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep secure", description="Certificates and Zenoh configs for a secured "
                                "deployment (mutual TLS, per-identity access control).")
    sub = p.add_subparsers(dest="cmd", required=True)
    i = sub.add_parser("init", help="write a CA, a key + certificate per identity, and DIR/NAME.json5 configs")
    i.add_argument("dir", metavar="DIR", help="directory to write into (created 0700)")
    i.add_argument("--hosts", nargs="+", default=[], metavar="HOST",
                   help="extra DNS names / IP addresses the router is reached by (SANs; localhost and "
                        "127.0.0.1 are always included)")
    i.add_argument("--force", action="store_true", help="replace existing keys and certificates")
    i.add_argument("--skip-existing", action="store_true",
                   help="do nothing (exit 0) when DIR already holds every certificate, e.g. in a one-shot container")
    i.add_argument("--rotate", action="store_true",
                   help="re-issue every identity certificate with the CA already in DIR (implies --force for them)")
    i.add_argument("--days", type=int, default=certs.DEFAULT_DAYS, help="certificate lifetime (default: %(default)s)")
    i.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help=f"router listen endpoint (default: {zenoh_configs.DEFAULT_ENDPOINT})")
    i.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help=f"endpoint the clients connect to (default: {zenoh_configs.DEFAULT_ENDPOINT})")
    i.add_argument("--mesh-listen", action="append", default=[], metavar="ENDPOINT",
                   help="also write mesh-router.json5: a second router (the operator side of a mesh) that listens "
                        "on ENDPOINT and joins the first at the --connect endpoint, under the router certificate")
    i.add_argument("--namespace", action="append", default=[], metavar="NS",
                   help="namespace(s) the access rules cover, repeatable (default: footstep)")
    i.add_argument("--ros2-domain", action="append", type=int, default=[], metavar="ID",
                   help="ROS_DOMAIN_ID(s) whose ROS 2 graph the gateway and ROS nodes may use, repeatable "
                        "(default: 0)")
    i.add_argument("--cert-path", default=None, metavar="PATH",
                   help="where the services will find DIR (e.g. /certs inside containers; default: DIR's "
                        "absolute path)")
    sub.add_parser("table", help="print the access table (identity x key)")
    return p


def _check_endpoints(eps: list[str]) -> None:
    for ep in eps:
        if not ep.startswith("tls/"):
            raise certs.CertError(f"secured endpoints are TLS only (tls/HOST:PORT), got {ep!r}")


def init(args: argparse.Namespace) -> int:
    directory = Path(args.dir)
    _check_endpoints(args.listen + args.connect + args.mesh_listen)
    have = certs.existing_files(directory)
    if args.skip_existing and len(have) == 2 + 2 * len(certs.IDENTITIES):
        print(f"footstep secure: {directory} already holds the CA and every identity; keeping them")
        return 0
    issued = certs.init(directory, args.hosts, days=args.days, force=args.force or args.rotate,
                        reuse_ca=args.rotate)
    cert_dir = Path(args.cert_path) if args.cert_path else directory.resolve()
    configs = zenoh_configs.write_all(directory, cert_dir, listen=args.listen or None, connect=args.connect or None,
                                      namespaces=[n.strip("/") for n in args.namespace] or None,
                                      mesh_listen=args.mesh_listen or None,
                                      ros2_domains=args.ros2_domain or None)
    ca = issued[0]
    print(f"footstep secure: CA {ca.cert} (key {ca.key.name}, 0600), valid until {ca.not_after:%Y-%m-%d %H:%M} UTC"
          + (" (kept)" if args.rotate else ""))
    for it in issued[1:]:
        print(f"  {it.name:<13} {it.cert.name:<17} key {it.key.name:<21} CN={it.name}, valid until "
              f"{it.not_after:%Y-%m-%d %H:%M} UTC")
    hosts = ", ".join(dict.fromkeys([*certs.DEFAULT_HOSTS, *args.hosts]))
    print(f"  certificate names (SAN): {hosts}; lifetime {args.days} days")
    print(f"footstep secure: Zenoh configs {', '.join(p.name for p in configs)} in {directory}")
    print(f"  router: footstep router --zenoh-config {directory / 'router.json5'}   (or: footstep up --secure "
          f"{directory})")
    if args.mesh_listen:
        print(f"  second router: footstep router --zenoh-config {directory / 'mesh-router.json5'}   (its clients: "
              f"--zenoh-config NAME.json5 --connect {args.mesh_listen[0]})")
    print(f"  a service: footstep service planner --zenoh-config {directory / 'planner.json5'}")
    print(f"  a client:  footstep plan --zenoh-config {directory / 'operator.json5'} ...")
    print("  copy only ca.pem, NAME.pem, NAME-key.pem and NAME.json5 to the machine that runs NAME; ca-key.pem "
          "stays where certificates are issued")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.cmd == "table":
            print(acl.table_markdown())
            return 0
        return init(args)
    except certs.CertError as e:
        print(f"footstep secure: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
