#!/usr/bin/env python3
"""Offline IQL's update restated in PyTorch, timed on this CPU: the reference for bench_rl's
BM_IqlUpdate (the same sizes: obs 39, action 4, 2 x 256 nets, batch 256, the paper's robot
settings). Written as an IQL implementation in PyTorch writes it (modules, autograd, Adam).

  /usr/bin/python3 bench/reference/iql_reference.py [--threads 1] [--updates 300]

Needs python3-torch (apt-get install python3-torch).
"""
import argparse
import math
import time

import torch
import torch.nn as nn

OBS, ACT, HIDDEN, BATCH = 39, 4, 256, 256
TAU, BETA, MAX_WEIGHT, DISCOUNT, POLYAK, LR = 0.7, 3.0, 100.0, 0.99, 0.005, 1e-4


def mlp(inputs, outputs):
    return nn.Sequential(nn.Linear(inputs, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
                         nn.Linear(HIDDEN, outputs))


class TwinQ(nn.Module):
    def __init__(self):
        super().__init__()
        self.q1, self.q2 = mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)

    def forward(self, obs, action):
        x = torch.cat([obs, action], dim=-1)
        return self.q1(x), self.q2(x)


class Iql:
    def __init__(self):
        self.actor, self.value = mlp(OBS, 2 * ACT), mlp(OBS, 1)
        self.critic, self.target = TwinQ(), TwinQ()
        self.target.load_state_dict(self.critic.state_dict())
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=LR)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=LR)
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=LR)

    def log_prob(self, obs, action):
        mu, log_std = self.actor(obs).chunk(2, dim=-1)
        log_std = -5 + 0.5 * (2 - (-5)) * (torch.tanh(log_std) + 1)
        a = action.clamp(-1 + 1e-6, 1 - 1e-6)
        z = (torch.atanh(a) - mu) * torch.exp(-log_std)
        gaussian = -0.5 * z ** 2 - log_std - 0.5 * math.log(2 * math.pi)
        return (gaussian - torch.log1p(-a ** 2 + 1e-12)).sum(-1, keepdim=True)

    def update(self, obs, action, reward, next_obs, not_done):
        with torch.no_grad():
            target_q = torch.min(*self.target(obs, action))
        u = target_q - self.value(obs)
        value_loss = (torch.where(u < 0, 1 - TAU, TAU) * u ** 2).mean()
        self.value_opt.zero_grad()
        value_loss.backward()
        self.value_opt.step()

        with torch.no_grad():
            y = reward + DISCOUNT * not_done * self.value(next_obs)
        q1, q2 = self.critic(obs, action)
        critic_loss = ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        with torch.no_grad():
            for p, tp in zip(self.critic.parameters(), self.target.parameters()):
                tp.mul_(1 - POLYAK).add_(POLYAK * p)

        with torch.no_grad():
            weight = torch.exp(BETA * (target_q - self.value(obs))).clamp(max=MAX_WEIGHT)
        actor_loss = -(weight * self.log_prob(obs, action)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--updates", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    n = 100_000
    data = [torch.randn(n, OBS), torch.tanh(torch.randn(n, ACT)), torch.randn(n, 1), torch.randn(n, OBS),
            torch.ones(n, 1)]
    agent = Iql()
    times = []
    for i in range(args.updates + 5):
        idx = torch.randint(0, n, (BATCH,))
        batch = [x[idx] for x in data]
        t0 = time.perf_counter()
        agent.update(*batch)
        if i >= 5:
            times.append(time.perf_counter() - t0)
    times.sort()
    median = times[len(times) // 2]
    print(f"iql_update median {median * 1e3:.3f} ms ({1 / median:.0f} updates/s), torch {torch.__version__}, "
          f"{args.threads} thread(s)")


if __name__ == "__main__":
    main()
