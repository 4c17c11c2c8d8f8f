"""Fisher-vector products of the Gaussian universal policy, flat-parameter helpers and a multi-RHS conjugate gradient.

CoMOGA needs H^-1 v for N + M vectors per preference (every objective and cost gradient), where H is the Fisher of
pi_theta(. | s, w) on the batch of that preference, i.e. the Hessian of mean KL(pi_old || pi_theta) at theta_old.
H is never formed: conjugate gradient only needs products H v. Because all N + M solves share H, `conjugate_gradient`
runs them as one [K, D] block so each iteration costs one *batched* Fisher-vector product instead of K separate ones.

Two ways to get H v, both exact at theta_old:

* `GaussianFisher` (closed form, the default). For a diagonal Gaussian with a state-independent log-std the KL
  Hessian is block diagonal: mean parameters get J^T diag(1/sigma^2) J / B (J = d mean / d theta over the batch) and
  each log-std entry gets 2 (the KL's curvature in log sigma). J v is a forward-mode jvp and J^T u a reverse-mode vjp
  whose forward pass is recorded once per batch, so a product costs about one forward + one backward pass and never
  builds a second-order graph.
* `KLHessianFisher` (double back-propagation of the mean KL). Generic for any distribution, kept as the reference
  the closed form is tested against.

Parameters are flattened in ``module.named_parameters()`` order; `flat_params` / `set_flat_params` / `flat_grad`
use that order, so a step from `comoga.aggregate` applies with ``set_flat_params(actor, flat_params(actor) + step)``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import nn
from torch.func import functional_call, jvp, vjp, vmap

FisherVP = Callable[[torch.Tensor], torch.Tensor]


# --------------------------------------------------------------------------------------------------------------------
# Flat parameters
# --------------------------------------------------------------------------------------------------------------------
def trainable_parameters(module: nn.Module) -> list[nn.Parameter]:
    return [p for p in module.parameters() if p.requires_grad]


def num_params(module: nn.Module) -> int:
    return sum(p.numel() for p in trainable_parameters(module))


def flat_params(module: nn.Module) -> torch.Tensor:
    """All trainable parameters as one detached vector [D] (named_parameters order)."""
    return torch.cat([p.detach().reshape(-1) for p in trainable_parameters(module)])


def set_flat_params(module: nn.Module, flat: torch.Tensor) -> None:
    """Write a [D] vector back into the trainable parameters, in place (no autograd history)."""
    params = trainable_parameters(module)
    total = sum(p.numel() for p in params)
    if flat.dim() != 1 or flat.numel() != total:
        raise ValueError(f"flat: expected a vector of {total} parameters, got shape {tuple(flat.shape)}")
    offset = 0
    with torch.no_grad():
        for p in params:
            n = p.numel()
            p.copy_(flat[offset : offset + n].view_as(p))
            offset += n


def flat_grad(
    output: torch.Tensor,
    params: Sequence[torch.Tensor],
    retain_graph: bool = False,
    create_graph: bool = False,
) -> torch.Tensor:
    """d output / d params as one vector; parameters the output does not depend on get zeros (e.g. log_std for a
    surrogate that only uses the mean), so every gradient has the same length D."""
    grads = torch.autograd.grad(
        output, list(params), retain_graph=retain_graph, create_graph=create_graph, allow_unused=True
    )
    return torch.cat([(torch.zeros_like(p) if g is None else g).reshape(-1) for p, g in zip(params, grads)])


# --------------------------------------------------------------------------------------------------------------------
# Fisher-vector products
# --------------------------------------------------------------------------------------------------------------------
def _batch_inputs(actor: nn.Module, obs: torch.Tensor, preference: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    if obs.dim() != 2:
        raise ValueError(f"obs: expected [B, obs_dim], got shape {tuple(obs.shape)}")
    if preference.dim() == 1:
        preference = preference.expand(obs.shape[0], -1)
    if preference.dim() != 2 or preference.shape[0] != obs.shape[0]:
        raise ValueError(f"preference: expected [N] or [B, N] with B={obs.shape[0]}, got {tuple(preference.shape)}")
    num_objectives = getattr(actor, "num_objectives", preference.shape[1])
    if preference.shape[1] != num_objectives:
        raise ValueError(f"preference: expected {num_objectives} entries per row, got {preference.shape[1]}")
    return obs.detach(), preference.detach().to(obs.dtype)


class _BlockFVP:
    """Shared plumbing: the [D] <-> [K, D] handling so callers may pass one vector or a block."""

    batched = True  # `comoga.aggregate` sends [K, D] blocks to callables that declare this

    num_params: int

    def _product(self, block: torch.Tensor) -> torch.Tensor:  # [K, D] -> [K, D]
        raise NotImplementedError

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        if v.dim() not in (1, 2) or v.shape[-1] != self.num_params:
            raise ValueError(f"v: expected [{self.num_params}] or [K, {self.num_params}], got {tuple(v.shape)}")
        single = v.dim() == 1
        block = v.unsqueeze(0) if single else v
        out = self._product(block.to(self.dtype))
        return out[0] if single else out


_ELEMENTWISE = (nn.ELU, nn.Tanh, nn.ReLU, nn.SiLU, nn.LeakyReLU, nn.Sigmoid, nn.Softplus, nn.GELU, nn.Identity)


class GaussianFisher(_BlockFVP):
    """Closed-form Fisher of a diagonal Gaussian policy with state-independent ``log_std`` (UniversalActor).

    H v = J^T diag(1/sigma^2) J v_mean / B  (+ 2 v_logstd on the log-std block), exactly the Hessian of
    mean_s sum_a KL(pi_old(.|s,w) || pi_theta(.|s,w)) at theta = theta_old. The actor's parameters are read once
    (theta_old); build a new instance after every parameter change.

    When ``actor.mean_net`` is an ``nn.Sequential`` of Linear layers and elementwise activations (UniversalActor),
    J v and J^T u are propagated by hand through the recorded layer inputs and activation slopes, K tangents at once
    as batched matmuls: no autograd graph, no per-vector Python loop, about 4 forward passes' worth of flops per
    block row. Any other actor goes through torch.func (vmap of jvp / vjp), which is generic but slower.
    """

    def __init__(self, actor: nn.Module, obs: torch.Tensor, preference: torch.Tensor, log_std_name: str = "log_std"):
        obs, preference = _batch_inputs(actor, obs, preference)
        named = [(n, p) for n, p in actor.named_parameters() if p.requires_grad]
        names = [n for n, _ in named]
        if log_std_name not in names:
            raise ValueError(f"actor: expected a parameter named {log_std_name!r} (state-independent log-std)")
        self.names = names
        self.shapes = [p.shape for _, p in named]
        self.sizes = [p.numel() for _, p in named]
        self.num_params = sum(self.sizes)
        self.dtype = named[0][1].dtype
        self.log_std_name = log_std_name
        log_std = dict(named)[log_std_name].detach()
        self._mean_names = [n for n in names if n != log_std_name]
        self._layers = self._mlp_layers(actor)
        with torch.no_grad():
            if self._layers is not None:
                self._record_mlp(actor, obs, preference)
                mean_shape = (obs.shape[0], self._layers[-1][1].shape[0])
            else:
                mean_shape = self._setup_func(actor, obs, preference, dict(named))
        self.batch_size = mean_shape[0]
        self._weight = (torch.exp(-2.0 * log_std) / self.batch_size).expand(mean_shape)  # diag(1/sigma^2) / B

    # ----------------------------------------------------------------------------------------------------------------
    @staticmethod
    def _mlp_layers(actor: nn.Module) -> list[tuple[str, torch.Tensor, torch.Tensor, nn.Module | None]] | None:
        """[(prefix, W, b, activation after it or None)] if the mean is cat(normalize(obs), w) -> Sequential MLP."""
        net = getattr(actor, "mean_net", None)
        if not isinstance(net, nn.Sequential) or not hasattr(actor, "normalize"):
            return None
        modules = list(net.named_children())
        layers = []
        i = 0
        while i < len(modules):
            name, mod = modules[i]
            if not isinstance(mod, nn.Linear) or mod.bias is None:
                return None
            act = None
            if i + 1 < len(modules) and not isinstance(modules[i + 1][1], nn.Linear):
                act = modules[i + 1][1]
                if not isinstance(act, _ELEMENTWISE):
                    return None
                i += 1
            layers.append((f"mean_net.{name}", mod.weight.detach(), mod.bias.detach(), act))
            i += 1
        return layers

    def _record_mlp(self, actor: nn.Module, obs: torch.Tensor, preference: torch.Tensor) -> None:
        h = torch.cat([actor.normalize(obs), preference], dim=-1)
        self._inputs: list[torch.Tensor] = []
        self._slopes: list[torch.Tensor | None] = []
        for _, weight, bias, act in self._layers:
            self._inputs.append(h)
            z = h @ weight.T + bias
            if act is None:
                self._slopes.append(None)
                h = z
            else:
                with torch.enable_grad():
                    zz = z.detach().requires_grad_(True)
                    out = act(zz)
                    (slope,) = torch.autograd.grad(out.sum(), zz)
                self._slopes.append(slope.detach())
                h = out.detach()

    def _mlp_product(self, tangents: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        # forward mode: d z_l = h_{l-1} dW_l^T + db_l + d h_{l-1} W_l^T,  d h_l = slope_l * d z_l
        dh = None
        for (prefix, weight, _, _), h_in, slope in zip(self._layers, self._inputs, self._slopes):
            dw, db = tangents[prefix + ".weight"], tangents[prefix + ".bias"]
            # [B, I] @ [I, K*O] in one GEMM, then [K, B, O]: 10-60 % faster here than the equivalent einsum
            k, o = dw.shape[0], dw.shape[1]
            dz = (h_in @ dw.reshape(k * o, -1).T).reshape(-1, k, o).transpose(0, 1) + db[:, None, :]
            if dh is not None:
                dz = dz + dh @ weight.T
            dh = dz if slope is None else dz * slope
        delta = dh * self._weight  # [K, B, A]: diag(1/sigma^2)/B J v
        # reverse mode: dW_l = delta_l^T h_{l-1}, db_l = sum_b delta_l, delta_{l-1} = (delta_l W_l) * slope_{l-1}
        out: dict[str, torch.Tensor] = {}
        for li in range(len(self._layers) - 1, -1, -1):
            prefix, weight, _, _ = self._layers[li]
            out[prefix + ".weight"] = delta.transpose(1, 2) @ self._inputs[li]  # [K, O, I]; 2-3x the einsum's speed
            out[prefix + ".bias"] = delta.sum(1)
            if li > 0:
                delta = delta @ weight
                prev_slope = self._slopes[li - 1]
                if prev_slope is not None:
                    delta = delta * prev_slope
        return out

    # ----------------------------------------------------------------------------------------------------------------
    def _setup_func(self, actor, obs, preference, named) -> tuple[int, int]:
        frozen = {self.log_std_name: named[self.log_std_name].detach()}
        frozen.update({n: b.detach() for n, b in actor.named_buffers()})
        self._mean_primals = {n: named[n].detach() for n in self._mean_names}

        def mean_fn(mean_params: dict[str, torch.Tensor]) -> torch.Tensor:
            return functional_call(actor, {**mean_params, **frozen}, (obs, preference))

        self._mean_fn = mean_fn
        with torch.enable_grad():
            mean, self._vjp_fn = vjp(mean_fn, self._mean_primals)
        return tuple(mean.shape)

    def _func_product(self, tangents: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        def jv(t: dict[str, torch.Tensor]) -> torch.Tensor:
            return jvp(self._mean_fn, (self._mean_primals,), (t,))[1]

        jv_block = vmap(jv)(tangents)  # [K, B, A]
        (jtu,) = vmap(self._vjp_fn)(jv_block * self._weight)
        return jtu

    # ----------------------------------------------------------------------------------------------------------------
    def _product(self, block: torch.Tensor) -> torch.Tensor:
        k = block.shape[0]
        parts = torch.split(block, self.sizes, dim=1)
        tangents = {n: part.reshape(k, *shape) for n, part, shape in zip(self.names, parts, self.shapes)}
        mean_tangents = {n: tangents[n] for n in self._mean_names}
        with torch.no_grad():
            prods = self._mlp_product(mean_tangents) if self._layers is not None else self._func_product(mean_tangents)
        pieces = []
        for name in self.names:
            if name == self.log_std_name:
                pieces.append(2.0 * tangents[name].reshape(k, -1))
            else:
                pieces.append(prods[name].reshape(k, -1))
        return torch.cat(pieces, dim=1)


class KLHessianFisher(_BlockFVP):
    """H v by double back-propagation of mean KL(pi_old || pi_theta) (any ``actor.distribution``); the reference.

    The first-order graph (d KL / d theta with create_graph) is built once and reused by every product.
    """

    def __init__(self, actor: nn.Module, obs: torch.Tensor, preference: torch.Tensor):
        obs, preference = _batch_inputs(actor, obs, preference)
        self.params = trainable_parameters(actor)
        self.num_params = sum(p.numel() for p in self.params)
        self.dtype = self.params[0].dtype
        with torch.no_grad():
            old = actor.distribution(obs, preference)
            old = torch.distributions.Normal(old.mean.detach(), old.stddev.detach())
        new = actor.distribution(obs, preference)
        kl = torch.distributions.kl_divergence(old, new).sum(-1).mean()
        self._grad = flat_grad(kl, self.params, retain_graph=True, create_graph=True)

    def _product(self, block: torch.Tensor) -> torch.Tensor:
        rows = []
        for v in block:  # a loop, not is_grads_batched: double-backward through every op is not vmap-safe
            rows.append(flat_grad(self._grad @ v, self.params, retain_graph=True).detach())
        return torch.stack(rows)


def make_fisher_vp(actor: nn.Module, obs: torch.Tensor, preference: torch.Tensor,
                   method: str = "closed_form") -> _BlockFVP:
    """The Fisher-vector product of `actor` on (obs, preference) at its current parameters, without damping.

    `obs` are raw observations (the actor normalises them itself); `preference` is [N] or [B, N]. The returned
    callable accepts [D] or [K, D] and has ``.batched = True`` and ``.num_params``.
    """
    if method == "closed_form":
        return GaussianFisher(actor, obs, preference)
    if method == "double_backprop":
        return KLHessianFisher(actor, obs, preference)
    raise ValueError(f"method: expected 'closed_form' or 'double_backprop', got {method!r}")


def as_block_fvp(fisher_vp: FisherVP) -> Callable[[torch.Tensor], torch.Tensor]:
    """A [K, D] -> [K, D] product from any FVP: batched ones (``.batched = True``) are called once on the block,
    plain [D] -> [D] callables once per row."""
    if getattr(fisher_vp, "batched", False):
        return fisher_vp
    return lambda block: torch.stack([fisher_vp(v) for v in block])


# --------------------------------------------------------------------------------------------------------------------
# Conjugate gradient with several right-hand sides
# --------------------------------------------------------------------------------------------------------------------
@dataclass
class CGResult:
    solutions: torch.Tensor  # [K, D]
    residual_norms: torch.Tensor  # [K], ||b - A x|| as tracked by the recursion
    rhs_norms: torch.Tensor  # [K], ||b||
    iterations: int

    @property
    def relative_residuals(self) -> torch.Tensor:
        return self.residual_norms / self.rhs_norms.clamp_min(torch.finfo(self.rhs_norms.dtype).tiny)


def conjugate_gradient(
    matvec: Callable[[torch.Tensor], torch.Tensor],
    rhs: torch.Tensor,
    iters: int,
    rtol: float = 1e-10,
) -> CGResult:
    """Solve A x_k = b_k for the K rows of `rhs` [K, D] at once; `matvec` maps a [K, D] block to A applied row-wise.

    Each row runs its own CG recursion (its own step sizes); they only share the product call. A row stops updating
    once ||r|| <= rtol ||b|| (or its curvature p^T A p is not positive, which a damped Fisher never gives), and the
    loop ends early when every row has stopped. A zero right-hand side gives a zero solution.
    """
    if rhs.dim() != 2:
        raise ValueError(f"rhs: expected [K, D], got shape {tuple(rhs.shape)}")
    if iters < 1:
        raise ValueError(f"iters: expected >= 1, got {iters}")
    x = torch.zeros_like(rhs)
    r = rhs.clone()
    p = r.clone()
    rr = (r * r).sum(1)
    rhs_norms = rr.sqrt()
    threshold = (rtol * rhs_norms) ** 2
    active = rr > threshold
    done = 0
    for _ in range(iters):
        if not bool(active.any()):
            break
        done += 1
        ap = matvec(p)
        pap = (p * ap).sum(1)
        active = active & (pap > 0)
        alpha = torch.where(active, rr / torch.where(active, pap, torch.ones_like(pap)), torch.zeros_like(pap))
        x = x + alpha[:, None] * p
        r = r - alpha[:, None] * ap
        rr_new = (r * r).sum(1)
        beta = torch.where(active, rr_new / torch.where(active, rr, torch.ones_like(rr)), torch.zeros_like(rr))
        p = torch.where(active[:, None], r + beta[:, None] * p, p)
        rr = torch.where(active, rr_new, rr)
        active = active & (rr > threshold)
    return CGResult(solutions=x, residual_norms=rr.clamp_min(0).sqrt(), rhs_norms=rhs_norms, iterations=done)


def damped(matvec: Callable[[torch.Tensor], torch.Tensor], damping: float) -> Callable[[torch.Tensor], torch.Tensor]:
    """v -> (H + damping I) v for a block product."""
    return lambda block: matvec(block) + damping * block


def solve_many(
    fisher_vp: FisherVP, rows: torch.Tensor, iters: int, damping: float, rtol: float = 1e-10
) -> CGResult:
    """(H + damping I)^-1 applied to every row of `rows` [K, D] with one batched FVP per CG iteration.

    A product with NaN/inf raises (CG would otherwise quietly stop on the NaN curvature and return zeros)."""
    block_fvp = as_block_fvp(fisher_vp)

    def checked(block: torch.Tensor) -> torch.Tensor:
        out = block_fvp(block)
        if out.shape != block.shape:
            raise ValueError(f"fisher_vp: expected a product of shape {tuple(block.shape)}, got {tuple(out.shape)}")
        if not bool(torch.isfinite(out.sum())):  # one reduction: NaN/inf propagate (40x cheaper than isfinite.all)
            raise ValueError("fisher_vp: the Fisher-vector product gave NaN or inf (is the actor or the batch finite?)")
        return out

    return conjugate_gradient(damped(checked, damping), rows, iters, rtol)
