"""abs-node: the ABS controller node (Tan & Tomizuka robust slip control)."""

from abs_common.cli import command

from .subcommands import identify, monitor, replay, run, shadow

main, build_parser = command("abs-node", __doc__, (run, replay, monitor, identify, shadow))

if __name__ == "__main__":
    main()
