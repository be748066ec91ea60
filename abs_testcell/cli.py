"""abs-testcell: closed-loop test-cell experiments, reports and comparisons."""

from abs_common.cli import command

from .subcommands import campaign, compare, errsim, report, run, scenarios

main, build_parser = command("abs-testcell", __doc__, (run, report, compare, campaign, scenarios, errsim))

if __name__ == "__main__":
    main()
