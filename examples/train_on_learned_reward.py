#!/usr/bin/env python3
"""ERL-VLM's reward in a Python RL loop: collect frames of drawer-open, have a teacher rate them,
fit a reward model to the ratings, wrap the env with it and train SAC on the learned reward.

    python3 examples/train_on_learned_reward.py --steps 5000
    python3 examples/train_on_learned_reward.py --teacher openai --base-url http://localhost:8000/v1 --model M

SAC is Stable-Baselines3's when it is installed, else the small PyTorch SAC below (Debian:
python3-torch); without either the script stops after the fit. The synthetic teacher (the
default) rates from ground-truth progress, offline; a VLM teacher rates the images themselves.
"""
import argparse
import copy

import numpy as np

import erlvlm

TASK = "open the drawer"
DRAWER_OPEN_M = 0.16  # progress is the drawer's opening in m (configs/drawer-open-quick.yaml)


def collect(env, episodes, rng):
    """Frames and ground-truth progress of episodes that follow the expert with some noise."""
    frames, progress = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=episode)
        noise = rng.uniform(0.0, 1.5)  # from near-expert to mostly random
        done = False
        while not done:
            action = np.clip(env.unwrapped.expert_action(obs) + rng.normal(0, noise, 4), -1, 1).astype(np.float32)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            frames.append(env.unwrapped.render_frame())
            progress.append(min(1.0, info["progress"] / DRAWER_OPEN_M))
    return np.stack(frames), np.array(progress)


class TorchSAC:
    """A small SAC (two critics, target critics, learned temperature) in PyTorch."""

    def __init__(self, obs_dim, act_dim, hidden=256, lr=3e-4, gamma=0.99, tau=0.005):
        import torch
        from torch import nn
        self.torch, self.gamma, self.tau = torch, gamma, tau

        def mlp(inp, out):
            return nn.Sequential(nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out))

        self.actor = mlp(obs_dim, 2 * act_dim)
        self.critics = nn.ModuleList([mlp(obs_dim + act_dim, 1) for _ in range(2)])
        self.targets = copy.deepcopy(self.critics)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.target_entropy = -act_dim
        self.opt_actor = torch.optim.Adam(self.actor.parameters(), lr)
        self.opt_critic = torch.optim.Adam(self.critics.parameters(), lr)
        self.opt_alpha = torch.optim.Adam([self.log_alpha], lr)

    def _sample(self, obs):
        mean, log_std = self.actor(obs).chunk(2, -1)
        std = log_std.clamp(-5, 2).exp()
        pre = mean + std * self.torch.randn_like(mean)
        action = self.torch.tanh(pre)
        normal = self.torch.distributions.Normal(mean, std)
        log_prob = (normal.log_prob(pre) - self.torch.log(1 - action.pow(2) + 1e-6)).sum(-1, keepdim=True)
        return action, log_prob

    def act(self, obs):
        with self.torch.no_grad():
            return self._sample(self.torch.as_tensor(obs, dtype=self.torch.float32)[None])[0][0].numpy()

    def update(self, batch):
        torch = self.torch
        obs, act, rew, nxt, done = (torch.as_tensor(x, dtype=torch.float32) for x in batch)
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            nxt_act, nxt_logp = self._sample(nxt)
            q_next = torch.min(*[t(torch.cat([nxt, nxt_act], -1)) for t in self.targets]) - alpha * nxt_logp
            target = rew[:, None] + self.gamma * (1 - done[:, None]) * q_next
        critic_loss = sum(((c(torch.cat([obs, act], -1)) - target) ** 2).mean() for c in self.critics)
        self.opt_critic.zero_grad()
        critic_loss.backward()
        self.opt_critic.step()
        new_act, logp = self._sample(obs)
        q = torch.min(*[c(torch.cat([obs, new_act], -1)) for c in self.critics])
        actor_loss = (alpha * logp - q).mean()
        self.opt_actor.zero_grad()
        actor_loss.backward()
        self.opt_actor.step()
        alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
        self.opt_alpha.zero_grad()
        alpha_loss.backward()
        self.opt_alpha.step()
        with torch.no_grad():
            for c, t in zip(self.critics.parameters(), self.targets.parameters()):
                t.mul_(1 - self.tau).add_(self.tau * c)


def train_torch_sac(env, steps, rng, start=1000, batch=256):
    obs_dim, act_dim = env.observation_space.shape[0], env.action_space.shape[0]
    agent = TorchSAC(obs_dim, act_dim)
    buf = {k: np.zeros((steps, d), np.float32) for k, d in (("o", obs_dim), ("a", act_dim), ("n", obs_dim))}
    rew, done = np.zeros(steps, np.float32), np.zeros(steps, np.float32)
    obs, _ = env.reset(seed=100)
    successes, learned_return, env_return = 0, 0.0, 0.0
    for t in range(steps):
        action = env.action_space.sample() if t < start else agent.act(obs)
        nxt, reward, terminated, truncated, info = env.step(action)
        buf["o"][t], buf["a"][t], buf["n"][t], rew[t], done[t] = obs, action, nxt, reward, terminated
        successes += info["success"]
        learned_return += reward
        env_return += info["env_reward"]
        obs = nxt
        if terminated or truncated:
            print(f"step {t + 1}: learned return {learned_return:.1f}, env return {env_return:.1f}, "
                  f"steps in success {successes}")
            successes, learned_return, env_return = 0, 0.0, 0.0
            obs, _ = env.reset()
        if t >= start:
            idx = rng.integers(0, t + 1, batch)
            agent.update((buf["o"][idx], buf["a"][idx], rew[idx], buf["n"][idx], done[idx]))
    return agent


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="SAC steps on the learned reward")
    parser.add_argument("--episodes", type=int, default=8, help="episodes of frames to rate")
    parser.add_argument("--teacher", default="synthetic", choices=["synthetic", "gemini", "openai"])
    parser.add_argument("--base-url", default="")
    parser.add_argument("--model", default="")
    args = parser.parse_args()
    rng = np.random.default_rng(0)

    env = erlvlm.make("drawer-open-v2", image_size=64, max_episode_steps=100)
    frames, progress = collect(env, args.episodes, rng)
    vlm = {k: v for k, v in (("base_url", args.base_url), ("model", args.model)) if v}
    teacher = erlvlm.Teacher(args.teacher, thresholds=[0.3], **vlm)
    answers = teacher.rate(frames, TASK, progress=progress)
    rated = [i for i, a in enumerate(answers) if a.ok]  # a failed query is never a rating
    ratings = np.array([answers[i].rating for i in rated])
    print(f"{len(rated)} of {len(frames)} frames rated: {np.bincount(ratings, minlength=3)} Bad/Average/Good")
    model = erlvlm.RewardModel.fit(frames[rated], ratings, image_size=64, epochs=10, reward_train_batch=128,
                                   progress=True)
    env = erlvlm.LearnedReward(env, model)

    try:
        from stable_baselines3 import SAC
    except ImportError:
        SAC = None
    if SAC is not None:
        SAC("MlpPolicy", env, verbose=1).learn(total_timesteps=args.steps)
        return
    try:
        import torch  # noqa: F401
    except ImportError:
        print("neither stable_baselines3 nor torch is installed: stopping after the fit")
        return
    train_torch_sac(env, args.steps, rng)


if __name__ == "__main__":
    main()
