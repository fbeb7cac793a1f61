"""PPO from TorchRL parts, set up to behave as Stable-Baselines3's PPO with the paper's Table 1.

Every setting is in ``agents.config.PPOConfig``, with its source. The pieces:

* actor: a tanh MLP of ``hidden`` layers -> action mean, a state-independent log-std (initial
  ``log_std_init``, softly bounded above by ``log_std_max``: ``SoftBoundedScale``), an
  ``IndependentNormal`` (not squashed: the environment clips, the buffer keeps the unclipped
  sample, as SB3 does) in a ``ProbabilisticActor``;
* critic: a separate tanh MLP of ``hidden`` layers -> value, in a ``ValueOperator``;
* orthogonal initialisation as SB3's ``ortho_init``: gain sqrt(2) on hidden layers, 0.01 on the
  action head, 1 on the value head, zero biases;
* advantage: ``GAE`` computed once per rollout, before the epochs;
* loss: ``ClipPPOLoss`` with the clip range, entropy and value coefficients, an L2 value loss
  without clipping, advantages normalised per minibatch;
* update: ``n_epochs`` passes over the rollout in minibatches of ``batch_size`` drawn without
  replacement (a ``ReplayBuffer`` with ``SamplerWithoutReplacement``), Adam (``adam_eps``) and the
  global gradient norm clipped to ``max_grad_norm``.

``n_steps`` counts per environment, as SB3 does (a rollout is ``n_steps x num_envs`` frames), so
that a Table 1 run means the same thing with 1 environment or 16.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.modules import IndependentNormal, ProbabilisticActor, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from agents.config import PPOConfig


def _mlp(n_in: int, n_out: int, hidden: tuple, out_gain: float) -> nn.Sequential:
    """Tanh MLP with SB3's orthogonal initialisation (hidden gain sqrt(2), output ``out_gain``)."""
    layers, width = [], n_in
    for size in hidden:
        layer = nn.Linear(width, size)
        nn.init.orthogonal_(layer.weight, gain=2**0.5)
        nn.init.zeros_(layer.bias)
        layers += [layer, nn.Tanh()]
        width = size
    head = nn.Linear(width, n_out)
    nn.init.orthogonal_(head.weight, gain=out_gain)
    nn.init.zeros_(head.bias)
    return nn.Sequential(*layers, head)


class SoftBoundedScale(nn.Module):
    """loc (*, A) -> (loc, scale (*, A)): a state-independent Gaussian scale with a soft upper bound.

    With ``log_std_max`` = L, log sigma = L - softplus(L - theta): near theta below L, at most L,
    and its gradient never vanishes as a clamp's would. The actions are clipped to their box, so a
    Gaussian much wider than the box only spreads the clipped actions over its two ends, and the
    entropy bonus would otherwise widen it without limit at no cost to the surrogate. With
    ``log_std_max`` None, sigma = exp(theta): SB3's parameterisation. theta starts where sigma is
    exp(``log_std_init``).
    """

    def __init__(self, size: int, log_std_init: float, log_std_max: float | None):
        super().__init__()
        self.log_std_max = log_std_max
        start = torch.full((size,), float(log_std_init))
        if log_std_max is not None:  # the inverse of the bound at log_std_init
            start = log_std_max - torch.log(torch.expm1(log_std_max - start))
        self.theta = nn.Parameter(start)

    def log_std(self) -> torch.Tensor:
        """log sigma (A,)."""
        if self.log_std_max is None:
            return self.theta
        return self.log_std_max - nn.functional.softplus(self.log_std_max - self.theta)

    def forward(self, loc: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return loc, self.log_std().exp().expand_as(loc)


def make_actor(obs_dim: int, action_dim: int, config: PPOConfig) -> ProbabilisticActor:
    """observation (*, obs_dim) -> action (*, action_dim), sampled from a diagonal Gaussian."""
    net = nn.Sequential(
        _mlp(obs_dim, action_dim, config.hidden, out_gain=0.01),
        SoftBoundedScale(action_dim, config.log_std_init, config.log_std_max),
    )
    module = TensorDictModule(net, in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        module,
        in_keys=["loc", "scale"],
        distribution_class=IndependentNormal,
        return_log_prob=True,
    )


def make_critic(obs_dim: int, config: PPOConfig) -> ValueOperator:
    """observation (*, obs_dim) -> state_value (*, 1)."""
    return ValueOperator(_mlp(obs_dim, 1, config.hidden, out_gain=1.0), in_keys=["observation"])


def make_loss(actor: ProbabilisticActor, critic: ValueOperator, config: PPOConfig) -> ClipPPOLoss:
    return ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=config.clip_range,
        entropy_coeff=config.ent_coef,
        critic_coeff=config.vf_coef,
        loss_critic_type="l2",
        normalize_advantage=True,
    )


def make_advantage(critic: ValueOperator, config: PPOConfig) -> GAE:
    return GAE(gamma=config.gamma, lmbda=config.gae_lambda, value_network=critic, average_gae=False)


def make_optimizer(loss: ClipPPOLoss, config: PPOConfig) -> torch.optim.Adam:
    return torch.optim.Adam(loss.parameters(), lr=config.learning_rate, eps=config.adam_eps)


def make_buffer(frames: int, config: PPOConfig) -> ReplayBuffer:
    """Holds one rollout; minibatches of ``batch_size`` are drawn without replacement."""
    return ReplayBuffer(
        storage=LazyTensorStorage(frames),
        sampler=SamplerWithoutReplacement(),
        batch_size=config.batch_size,
    )


def ppo_update(
    rollout: TensorDictBase,
    loss: ClipPPOLoss,
    advantage: GAE,
    optimizer: torch.optim.Optimizer,
    buffer: ReplayBuffer,
    config: PPOConfig,
) -> dict:
    """One PPO update on a rollout (num_envs, n_steps): GAE once, then the epochs of minibatches.

    Returns the mean of each loss term over the minibatches, and the clip fraction.
    """
    with torch.no_grad():
        advantage(rollout)
    data = rollout.reshape(-1)
    buffer.empty()
    buffer.extend(data)
    sums = {"loss_objective": 0.0, "loss_critic": 0.0, "loss_entropy": 0.0, "clip_fraction": 0.0}
    count = 0
    params = [p for group in optimizer.param_groups for p in group["params"]]
    batches = -(-data.numel() // config.batch_size)  # SB3 keeps the last, smaller minibatch
    for _ in range(config.n_epochs):
        for _ in range(batches):
            minibatch = buffer.sample()
            terms = loss(minibatch)
            total = terms["loss_objective"] + terms["loss_critic"] + terms["loss_entropy"]
            optimizer.zero_grad()
            total.backward()
            nn.utils.clip_grad_norm_(params, config.max_grad_norm)
            optimizer.step()
            for key in sums:
                sums[key] += float(terms[key].detach()) if key in terms.keys() else 0.0
            count += 1
    return {key: value / count for key, value in sums.items()}
