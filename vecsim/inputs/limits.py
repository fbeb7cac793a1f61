"""The bounds every input is checked against, in one place (each refusal names its bound)."""

MAX_MAGNITUDE = 1e9  # SI values beyond this are typos (10 t is 1e4 kg; 1e300 overflows the physics)
MAX_GAMMA = 1e6  # soft-DTW smoothing: beyond it the soft-min is a plain mean and the values overflow
# below it soft-DTW is plain DTW to the last digit of float32, and a subnormal gamma divides to infinity
MIN_GAMMA = 1e-6
# rad/s -> the classifier's unit: beyond these the scaled rates of a deployer (gyro noise 1e-6 rad/s
# to rates of 0.1 rad/s) underflow to zero or their squared differences overflow float32
RATE_SCALE_RANGE = (1e-3, 1e9)
NOISE_MULTIPLIER_RANGE = (1e-3, 1e3)  # of the manifest's noise: beyond them the noise is not a sensor's
REWARD_WEIGHT_RANGE = (1e-6, 1e6)  # a nonzero Eq. 11 weight; outside it a term is lost beside the others
MAX_GYRO_RATE = 10.0  # rad/s (573 deg/s): above the measurement range of spacecraft rate gyros
MAX_SEED = 2**31 - 1  # numpy RandomState takes 32-bit seeds; offsets (seed + 1, ...) need headroom
MAX_SPACECRAFT = 1_000_000  # simulated at once: about 2 GB of state and response at the shipped sizes
MAX_FRAMES = 10**10  # environment steps of a training: a Table 1 run takes 1e6 to 1e7
MAX_THREADS = 1024  # torch threads of a process: beyond any host's cores
MAX_CANDIDATES = 1000  # sequences a training scores after every update (rollout episodes, policy draws)
MIN_REALISATIONS = 2  # noisy responses per configuration that calibrate a classifier: one has no spread
MAX_SERIES = 100_000  # samples of a classifier series: soft-DTW's cost and memory go with their square
MAX_SLOTS = 1000  # slots an episode; bounds the memory of an episode's response
MAX_SLOT_STEPS = 100_000  # integration steps a slot; a longer slot is a typo, not a manoeuvre
SAMPLING_RTOL = 1e-3  # a telemetry sample may lie this part of a step off its regular time (float32 clocks)
UNCERTAINTY_LIMIT = 0.1  # an [uncertainty] sigma times --uncertainty: beyond, no longer a small deviation
