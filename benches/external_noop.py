"""A client that computes nothing (a constant unit descriptor per frame), so that
`cargo bench --bench external` measures the protocol's round trip alone."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "../clients/python"))
from lifelong_bench_client import Method, run  # noqa: E402

ROW = [0.25] * 16


class Noop(Method):
    descriptor_dim = 16

    def describe(self, frames):
        return [ROW] * frames.n


if __name__ == "__main__":
    run(Noop)
