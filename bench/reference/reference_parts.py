#!/usr/bin/env python3
"""Times the reference implementation's expensive parts in PyTorch, on this CPU.

The project's speed target compares a whole run with the reference (PEBBLE's PyTorch code, as
ERL-VLM ships it), whose parts were measured on one CPU (torch 1.13 + OpenBLAS, 1 thread, freed
memory kept). This script measures the same computations on whatever CPU it runs on, so that
the comparison can be made on the machine at hand (docs/TRAIN.md, "The reference's
computations on the Intel VM"). It is our own PyTorch code of the same sizes and operations,
written in the reference's style (torch modules + autograd + torch.optim.Adam, float32), not
the reference's code. Renders are not here (they need MuJoCo): `bench_env`'s BM_Render/full is
the reference's render (as the scene XML says: shadows, multisampling, reflections),
BM_Render/fast ours.

  sac_update     SAC at batch 512: obs 39, action 4, actor and twin critic 3 x 256, a tanh
                 Gaussian policy, learned temperature, target net soft-updated every 2 updates.
  entropy_update PEBBLE's state-entropy reward for a batch of 512 against N stored states (the
                 reference's brute-force distance loop in chunks of 500, k = 5), plus the update.
  infer_256      the 3-member reward CNN (conv 5/3/3/3, strides 3/2/2/2, 16/32/64/128 filters,
                 linear, tanh) on 256 images of 224 x 224 under no_grad, uint8 frames converted.
  infer_1        the same for one image (the reward of each env step).
  act            the policy's action for one observation (each env step), under no_grad.
  fit_step       one step of the ensemble's fit: each member its own batch of 512 images, the
                 rating model's MAE loss, backward, Adam.

Run it as the reference's figures were taken: one thread (or --threads 2), freed memory kept for
reuse, which made the reference's fit step 7x faster:

  apt-get install python3-torch
  GLIBC_TUNABLES=glibc.malloc.mmap_max=0:glibc.malloc.trim_threshold=4294967295:\
glibc.malloc.top_pad=67108864:glibc.malloc.arena_max=1 /usr/bin/python3 bench/reference/reference_parts.py

(/usr/bin/python3: Debian's python, the one python3-torch installs into.) It prints one line
per part: the median and the range of the repeats, in ms. compare.py, beside it, sums these
parts and ours over the paper schedule.
"""
import argparse
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

OBS, ACT, HIDDEN, BATCH = 39, 4, 256, 512


def mlp(inputs, outputs):
    return nn.Sequential(nn.Linear(inputs, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
                         nn.Linear(HIDDEN, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, outputs))


class Actor(nn.Module):
    def __init__(self):
        super().__init__()
        self.trunk = mlp(OBS, 2 * ACT)

    def sample(self, obs):
        mu, log_std = self.trunk(obs).chunk(2, dim=-1)
        log_std = -5 + 0.5 * (2 - (-5)) * (torch.tanh(log_std) + 1)
        std = log_std.exp()
        pre = mu + std * torch.randn_like(mu)
        action = torch.tanh(pre)
        log_prob = (-0.5 * ((pre - mu) / std) ** 2 - log_std - 0.5 * torch.log(torch.tensor(2 * torch.pi)))
        # The tanh's change of variables, in its numerically stable form.
        log_prob = log_prob - 2 * (torch.log(torch.tensor(2.0)) - pre - F.softplus(-2 * pre))
        return action, log_prob.sum(-1, keepdim=True)


class Critic(nn.Module):
    def __init__(self):
        super().__init__()
        self.q1, self.q2 = mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)

    def forward(self, obs, action):
        x = torch.cat([obs, action], dim=-1)
        return self.q1(x), self.q2(x)


class Sac:
    def __init__(self):
        self.actor, self.critic, self.target = Actor(), Critic(), Critic()
        self.target.load_state_dict(self.critic.state_dict())
        self.log_alpha = torch.tensor(0.1).log().requires_grad_(True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-4, betas=(0.9, 0.999))
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=3e-4, betas=(0.9, 0.999))
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=3e-4, betas=(0.9, 0.999))
        self.updates = 0

    def update(self, obs, action, reward, next_obs, not_done):
        alpha = self.log_alpha.exp().detach()
        with torch.no_grad():
            next_action, next_log_prob = self.actor.sample(next_obs)
            tq1, tq2 = self.target(next_obs, next_action)
            target_q = reward + not_done * 0.99 * (torch.min(tq1, tq2) - alpha * next_log_prob)
        q1, q2 = self.critic(obs, action)
        critic_loss = F.mse_loss(q1, target_q) + F.mse_loss(q2, target_q)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()

        new_action, log_prob = self.actor.sample(obs)
        aq1, aq2 = self.critic(obs, new_action)
        actor_loss = (alpha * log_prob - torch.min(aq1, aq2)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        alpha_loss = (self.log_alpha.exp() * (-log_prob - (-ACT)).detach()).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()

        self.updates += 1
        if self.updates % 2 == 0:
            with torch.no_grad():
                for p, tp in zip(self.critic.parameters(), self.target.parameters()):
                    tp.mul_(0.995).add_(0.005 * p)


def state_entropy(obs, stored, k=5, chunk=500):
    with torch.no_grad():
        dists = [torch.norm(obs[:, None, :] - stored[None, start:start + chunk, :], dim=-1, p=2)
                 for start in range(0, len(stored), chunk)]
        return torch.kthvalue(torch.cat(dists, dim=1), k=k + 1, dim=1).values.unsqueeze(1)


def reward_net():
    return nn.Sequential(nn.Conv2d(3, 16, 5, stride=3), nn.ReLU(), nn.Conv2d(16, 32, 3, stride=2), nn.ReLU(),
                         nn.Conv2d(32, 64, 3, stride=2), nn.ReLU(), nn.Conv2d(64, 128, 3, stride=2), nn.ReLU(),
                         nn.Flatten(), nn.Linear(128 * 8 * 8, 1), nn.Tanh())


def to_input(frames):
    return frames.permute(0, 3, 1, 2).float() / 255.0


def rating_mae(returns, labels, classes=3, k=30.0):
    """The rating model of eq. 1 with the MAE loss of eq. 3 (bounds from the batch's label counts)."""
    r = (returns - returns.min()) / (returns.max() - returns.min() + 1e-8)
    ranked = torch.sort(r.detach()).values
    # Upper bound of class i: the value at rank (labels <= i) - 1 (rank 0 when a class is absent).
    bounds = [ranked[max(int(c) - 1, 0)] for c in torch.bincount(labels, minlength=classes).cumsum(0)[:-1]]
    lower, upper = [torch.tensor(0.0)] + bounds, bounds + [torch.tensor(1.0)]
    logits = torch.stack([-k * (r - lo) * (r - up) for lo, up in zip(lower, upper)], dim=1)
    return (F.softmax(logits, dim=1) - F.one_hot(labels, classes)).abs().sum(1).mean()


def timed(fn, repeats, warmup=2):
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(1000 * (time.perf_counter() - start))
    return times


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--stored-states", type=int, default=10000)
    parser.add_argument("--parts", default="sac_update,entropy_update,infer_256,infer_1,act,fit_step")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(1)

    sac = Sac()
    obs, next_obs = torch.randn(BATCH, OBS), torch.randn(BATCH, OBS)
    action, reward = torch.rand(BATCH, ACT) * 2 - 1, torch.randn(BATCH, 1)
    not_done = torch.ones(BATCH, 1)
    stored = torch.randn(args.stored_states, OBS)
    members = [reward_net() for _ in range(3)]
    fit_opt = torch.optim.Adam([p for m in members for p in m.parameters()], lr=3e-4)
    frames_256 = torch.randint(0, 256, (256, 224, 224, 3), dtype=torch.uint8)
    fit_frames = [torch.randint(0, 256, (BATCH, 224, 224, 3), dtype=torch.uint8) for _ in members]
    fit_labels = [torch.randint(0, 3, (BATCH,)) for _ in members]

    def infer(frames):
        with torch.no_grad():
            x = to_input(frames)
            return torch.stack([m(x) for m in members]).mean(0)

    def fit_step():
        loss = sum(rating_mae(m(to_input(f)).squeeze(1), y) for m, f, y in zip(members, fit_frames, fit_labels))
        fit_opt.zero_grad()
        loss.backward()
        fit_opt.step()

    def act():
        with torch.no_grad():
            return sac.actor.sample(obs[:1])[0].numpy()

    def entropy_update():
        sac.update(obs, action, state_entropy(next_obs, stored), next_obs, not_done)

    parts = {
        "sac_update": (lambda: sac.update(obs, action, reward, next_obs, not_done), args.repeats),
        "entropy_update": (entropy_update, max(3, args.repeats // 4)),
        "infer_256": (lambda: infer(frames_256), max(3, args.repeats // 4)),
        "infer_1": (lambda: infer(frames_256[:1]), args.repeats),
        "act": (act, 5 * args.repeats),
        "fit_step": (fit_step, max(3, args.repeats // 5)),
    }
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), {args.stored_states} stored states")
    for name in args.parts.split(","):
        fn, repeats = parts[name]
        t = timed(fn, repeats)
        print(f"{name:15s} median {statistics.median(t):9.2f} ms   range {min(t):9.2f} - {max(t):9.2f} ms"
              f"   ({repeats} repeats)")


if __name__ == "__main__":
    main()
