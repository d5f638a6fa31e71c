"""The run's result: which controller a run returns, kept apart from the learning.

At each walk test the tracker ranks the actor: the best controller by the walk test,
then the pushes it survives (``cpgrl.evaluate``'s protocol, the largest each way, ranked
by ``algo.result_rank``), then the walk test's distance; ties keep the earlier. A
walking result not beaten for ``algo.settle_after`` walk tests in a row is settled.
"""

from __future__ import annotations

from cpgrl.cpg.feedback import FeedbackActor
from cpgrl.evaluate import EvalConfig, evaluate_controller
from cpgrl.evaluate import summary as eval_summary
from cpgrl.gait import WalkCriterion


def result_score(
    walks: bool, forward_ns: float, backward_ns: float, tie: float, rank: str = "sum"
) -> list:
    """The result's ranking key, compared as a tuple (higher is better): whether the
    controller walks, then the pushes it survives (``rank="sum"``: forward + backward;
    ``"weaker"``: the smaller of the two, then the sum), then ``tie`` (the walk test's
    distance for a walking controller, the time survived for one that fell)."""
    pushes = [min(forward_ns, backward_ns)] if rank == "weaker" else []
    return [int(walks), *pushes, forward_ns + backward_ns, tie]


def actor_copy(actor: FeedbackActor) -> dict:
    return {"gains": actor.gains.detach().clone(), "w_act": actor.w_act.detach().clone()}


class ResultTracker:
    """Keeps the result and whether it has settled; its state lives in the
    :class:`~cpgrl.algos.cpg_ac.loop.TrainState` (``result``, ``held``, ``settled``),
    which a checkpoint saves."""

    def __init__(self, algo, criterion: WalkCriterion, protocol: EvalConfig):
        self.algo, self.criterion, self.protocol = algo, criterion, protocol

    def track(self, state, ev: dict, first: bool, ep: int, m: dict) -> None:
        """After the walk test ``ev`` of episode ``ep`` (``first``: its first pass):
        rank the actor, keep it if it beats the result, count how long a walking
        result has held. Writes the push numbers and ``result_episode`` into the
        episode's metrics ``m``."""
        algo = self.algo
        res = state.result
        walking_result = res is not None and res["score"][0] == 1
        if ev["walks"]:
            due = first or not walking_result or (ep + 1) % algo.result_every < algo.rollout_batch
            if not due:  # a walking controller, but not ranked this time
                self._held(state, ep)
                return
            full = evaluate_controller(state.env.config, state.env.cpg_config, state.actor,
                                       self.protocol, self.criterion)  # fmt: skip
            fwd = full["largest_push_forward_ns"] or 0.0
            back = full["largest_push_backward_ns"] or 0.0
            score = result_score(True, fwd, back, ev["distance_m"], algo.result_rank)
            m.update(eval_push_forward_ns=fwd, eval_push_backward_ns=back)
            evaluation = full
        else:
            score = result_score(False, 0.0, 0.0, ev["time_survived_s"], algo.result_rank)
            evaluation = None
        if res is None or tuple(score) > tuple(res["score"]):
            state.result = {"episode": ep + 1, "score": score, "actor": actor_copy(state.actor),
                            "evaluation": None if evaluation is None else eval_summary(evaluation)}  # fmt: skip
            state.held = 0
            m["result_episode"] = ep + 1
        else:
            self._held(state, ep)

    def _held(self, state, ep: int) -> None:
        if state.result is None or state.result["score"][0] != 1:
            return
        state.held += 1
        if state.held >= self.algo.settle_after and state.settled is None:
            state.settled = {"episode": ep + 1, "result_episode": state.result["episode"],
                             "result_gains": [float(g) for g in state.result["actor"]["gains"]],
                             "result_evaluation": state.result["evaluation"]}  # fmt: skip
