"""Shared by the script tests (tests/*_test.py): collected failures and a common ending."""
import sys

FAILURES = []


def check(cond, what):
    """Records `what` as a failure unless `cond`; returns cond."""
    if not cond:
        FAILURES.append(what)
        print("FAIL:", what, file=sys.stderr)
    return cond


def finish(name):
    """The exit status after all cases: 1 if any failed."""
    if FAILURES:
        print(f"{len(FAILURES)} failures", file=sys.stderr)
        return 1
    print(f"all {name} cases passed", file=sys.stderr)
    return 0
