"""plant-node: the brake test cell emulator on the bus."""

from abs_common.cli import command

from .subcommands import plants, run, surfaces

main, build_parser = command("plant-node", __doc__, (run, surfaces, plants))

if __name__ == "__main__":
    main()
