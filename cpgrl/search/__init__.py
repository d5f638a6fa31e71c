"""Black-box search over the feedback gains behind one ask / tell interface: the methods
(:mod:`cpgrl.search.methods`) and the loop every one of them runs
(:mod:`cpgrl.search.loop`), under the benchmark protocol's ledger and result rule."""

from cpgrl.search.loop import (
    METRICS,
    SearchLoopConfig,
    SearchState,
    build_search,
    population_returns,
    run_search,
)
from cpgrl.search.methods import SEARCHES, SearchMethod

__all__ = ["METRICS", "SEARCHES", "SearchLoopConfig", "SearchMethod", "SearchState",
           "build_search", "population_returns", "run_search"]
