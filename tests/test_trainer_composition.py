"""The learner's parts compose with torchrl's own loop: a Collector yielding one episode
per batch, a Trainer hook for the critic's on-line EM, the LossModule and an optimiser."""

from __future__ import annotations

import copy

import torch
from torchrl.collectors import Collector
from torchrl.trainers import Trainer

from cpgrl.algos.cpg_ac import (
    AlgoConfig,
    CPGActorLoss,
    build,
    exploration_policy,
)
from cpgrl.algos.critics import CriticConfig
from cpgrl.cpg.feedback import ActorConfig, initial_gains
from cpgrl.cpg.network import CPGConfig
from cpgrl.envs.virtual import VirtualEnvConfig

FEATURES = ["hip_z", "hip_vel", "theta", "dtheta", "contact", "action_delta_flexor"]


def test_runs_under_torchrl_trainer():
    algo = AlgoConfig(
        episodes=1,
        update={"kind": "dq_du", "optimizer": "adam", "lr": 0.05},
        exploration={"kind": "action", "sigma": 0.5},
    )
    state = build(VirtualEnvConfig(episode_s=0.6), CPGConfig(), ActorConfig(seed=2),
                  CriticConfig(features=FEATURES), algo, seed=2)  # fmt: skip
    env, actor, critic = state.env, state.actor, state.critic
    policy = exploration_policy(actor, state.noise)
    n_episodes, steps = 3, env.config.max_steps
    collector = Collector(env, policy=policy, frames_per_batch=steps, total_frames=n_episodes * steps,
                          trajs_per_batch=1, traj_format="cat")  # fmt: skip
    loss = CPGActorLoss(actor, critic)
    trainer = Trainer(collector=collector, total_frames=n_episodes * steps, frame_skip=1,
                      optim_steps_per_batch=1, loss_module=loss, optimizer=state.update.optimizer,
                      clip_grad_norm=False, progress_bar=False)  # fmt: skip
    seen, shadow = [], copy.deepcopy(actor)
    shadow_opt = torch.optim.Adam(shadow.parameters(), lr=algo.update.lr)

    def critic_hook(batch):
        # phase 1's critic pass, then what the actor step must be on this same episode
        batch = batch.to_tensordict()
        done = batch["next", "done"].flatten()
        assert done[-1] and not done[:-1].any()  # exactly one episode per batch
        critic.update(batch, None, algo.gamma)
        shadow_opt.zero_grad()
        CPGActorLoss(shadow, critic)(batch)["loss_actor"].backward()
        shadow_opt.step()
        seen.append(batch.shape[0])
        return batch

    trainer.register_op("batch_process", critic_hook)
    trainer.train()
    collector.shutdown()
    assert len(seen) >= 1 and int(critic.net.t) == sum(seen)
    torch.testing.assert_close(actor.gains, shadow.gains)  # the Trainer's step is the loss's step
    assert not torch.equal(actor.gains, initial_gains(ActorConfig(seed=2)))  # it did learn
