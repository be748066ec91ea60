"""abs-testcell: closed-loop test-cell experiments, reports and comparisons."""

from abs_common.cli import command

from .subcommands import compare, errsim, report, run, scenarios

main, build_parser = command("abs-testcell", __doc__, (run, report, compare, scenarios, errsim))

if __name__ == "__main__":
    main()
