"""``jaxswarm-bench``: how fast the environment and the learners run on this machine.

- ``cli``: the command's flags and its run;
- ``plan``: what each mode (``--smoke``, ``--quick``, ``--full``) measures;
- ``suite``: runs a plan's cases in order, each record annotated with its share of the peaks;
- ``probes``: the machine (matmul peaks, bandwidth, CPU, versions, load);
- ``cases``: the paper's learner, the fit alone and the headline command, timed;
- ``env``, ``coverage``: the environment alone, and the coverage learner beside rejax's PQN;
- ``flops``, ``hlo``: the paper's learner's FLOPs and bytes, and kernels per step from the HLO;
- ``timing``: warm-up and median of jitted calls;
- ``summary``, ``report``: the targets and the JSON document; ``README.md`` and the figure.
"""
