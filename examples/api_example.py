import numpy as np

from locsec import fisher, letter_scenario, metrics, rollout

np.set_printoptions(precision=3)

# Fisher information, batched over positions (Section II-A, eq. (3)).
nodes = np.array([[5.0, 3.0], [5.0, 10.0], [10.0, 10.0]])
print(f"det J at the origin: {fisher.det_fim([0.0, 0.0], nodes):.6f}")
print("grad det J at (1, 2):", fisher.grad_det_fim([1.0, 2.0], nodes))  # eqs. (11)-(12)

# The letter's Monte Carlo study: 100 runs of its controller at alpha = 4.5 and of the nominal
# policy, on common random numbers (same seed: same disturbances and measurement noise).
scenario = letter_scenario()
plant = scenario.build_plant()  # network, dynamics (2), nominal policy, 10 steps
adversary = scenario.build_adversary(plant)  # the adversary's particle filter (2000 particles)
start = scenario.build_start()
nominal = rollout(plant, scenario.build_nominal(), adversary, start, runs=100, seed=0)
taylor = rollout(plant, scenario.build_controller(alpha=4.5), adversary, start, runs=100, seed=0)
print("E det J(p_t), t = 0..10, nominal:", metrics.mean_det_j(nominal))  # Fig. 2(b)
print("E det J(p_t), t = 0..10, taylor: ", metrics.mean_det_j(taylor))
print(f"psi = {metrics.psi(nominal, taylor):.3f}, chi = {metrics.chi(nominal, taylor):.2f} m")

# Bring your own controller: anything with .name, .settings and
# .decide(plant, t, x_ce, nominal, rng, memory, belief) -> Decision(delta, memory, converged,
# plan, stuck); see locsec.control.base.
horizon = scenario.build_controller(name="horizon", alpha=1.0, horizon=10)
print("built:", horizon.name, "H =", horizon.horizon)
