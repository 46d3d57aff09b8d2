"""`copilot bundle`: inspect a skill-model bundle."""

from __future__ import annotations

from copilot.cli.shared import fail


def register(sub) -> None:
    parser = sub.add_parser("bundle", help="inspect a skill-model bundle")
    actions = parser.add_subparsers(dest="bundle_command", required=True, metavar="ACTION")
    show = actions.add_parser("show", help="check a bundle (format, names, hashes, shapes) and print its manifest "
                              "and metrics", description="Load the bundle folder with every check the service "
                              "applies and print its manifest, training config and metrics.")
    show.add_argument("path", nargs="?", default=None, help="bundle folder (default: the one shipped in the package)")
    show.set_defaults(func=_bundle_show)


def _bundle_show(args) -> int:
    from copilot.skills.bundle import BundleError, describe, load_bundle
    from trainer.skill_report import format_report

    try:
        bundle = load_bundle(args.path)
        print(describe(bundle))
        if bundle.manifest.get("metrics"):
            print(format_report(bundle.manifest["metrics"]))
    except BundleError as error:
        return fail("copilot bundle show", error)
    return 0
