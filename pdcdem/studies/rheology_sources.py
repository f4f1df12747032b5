"""Where the rheology study's published 2D numbers come from, as the report cites them.

The criteria (rheology_criteria.py, fixed before the full study ran) hold the numbers they
judge with; this module holds only the account of their sources and the published numbers
that no criterion judges (GDR MiDi's solid fraction path), so that citing a source more
exactly does not touch the criteria file or its commit.

Found with the code search (the `search` and `find_string` tools over public repositories):
the TensorDEM repository (github.com/cxs503/TensorDEM) archives the text of both papers
(their arXiv versions, the PDFs pinned by SHA-256) and cuts verbatim excerpts around chosen
anchors, in benchmarks/plane_shear_mu_i/runs/provenance_archive/{dacruz2005,gdr_midi2004}
_excerpts.txt (commit ee7ba6b). The numbers below are read from those excerpts; the papers'
own PDFs were not in the searchable sources.
"""
from __future__ import annotations

import math

ARCHIVE = ("the verbatim excerpts of the arXiv text archived in the TensorDEM repository "
           "(github.com/cxs503/TensorDEM, benchmarks/plane_shear_mu_i/runs/provenance_archive/, commit ee7ba6b)")

DA_CRUZ = {
    "arxiv": "arXiv:cond-mat/0503682",
    "mu": ("Sec. IV B, Eq. (14): mu* ~ mu*_min + b I with mu*_min ~ 0.22 and b ~ 1.0 (for mu != 0), mu* the shear "
           "stress over the pressure averaged over the central part of the layer; 'mu* tends to saturate for I >= 0.2'"),
    "phi": ("Sec. IV A, Eq. (13): nu(I) ~ nu_max - a I with nu_max ~ 0.81 and a ~ 0.3 (for mu = 0.4); later in the "
            "text a = 0.31 for mu = 0.4 (0.38 for mu = 0, 0.37 for mu = 0.8), and nu_max falls with mu (Fig. 6a)"),
    "thin": ("in a thin layer the dilatancy and friction laws are not affected but nu_max = 0.78 instead of 0.81 for "
             "mu = 0.4 (0.82 instead of 0.84 for mu = 0); the excerpt does not say how thin"),
    "inertial": ("their Eq. (16), S = mu*_min P + b sqrt(m P) gamma_dot, which the text derives from the definition "
                 "of I and Eq. (14), makes their I = gamma_dot sqrt(m / P) with m the grain's mass: for a disk of "
                 "diameter d, sqrt(pi / 4) = 0.886 times this study's gamma_dot d sqrt(rho / P)"),
}

GDR_MIDI = {
    "arxiv": "arXiv:cond-mat/0312502",
    "phi": ("Sec. 3.2 (plane shear, numerical simulations), Fig. 2f: '<Phi> reaches its maximum, 0.85, in the "
            "quasi-static limit I ~ 0, decreases gently linearly with I down to 0.80 for I ~ 0.1 and decreases more "
            "rapidly for larger I'"),
    "mu": ("Fig. 2e, in words only: mu_eff 'starts from a finite value mu_S', 'remains approximately shear rate "
           "independent in the quasi-static regime (I < 10^-3)' and increases for larger I up to a threshold where it "
           "saturates; the wall's shear over normal force and the bulk's tau / P 'give approximately the same "
           "results'. No fitted mu_S, mu_2 or I_0 in the excerpts"),
    "unknown": ("the excerpts give neither the simulations' dimension, contact friction nor restitution (Fig. 2e "
                "shows 'two different simulations and different values of the restitution coefficient e and "
                "interparticle friction mu_p')"),
    # the solid fraction path as a line through the two numbers (I <= 0.1, where the text calls it linear)
    "phi_0": 0.85, "phi_at": (0.1, 0.80),
}

SEARCHED = ("searched: the docs, pages, issues and code corpora for 'GDR MiDi' / 'On dense granular flows' / "
            "'da Cruz rheophysics plane shear' and the exact strings of the excerpts")


def gdr_midi_phi(i):
    """GDR MiDi's plane-shear solid fraction, the line through (0, 0.85) and (0.1, 0.80)."""
    i0, p1 = GDR_MIDI["phi_at"]
    return GDR_MIDI["phi_0"] - (GDR_MIDI["phi_0"] - p1) / i0 * i


def da_cruz_i_factor(mean_r: float, r_min: float, r_max: float) -> float:
    """Their I over ours for radii uniform in [r_min, r_max]: sqrt(m / P) over d sqrt(rho / P) with
    m = rho pi <R^2> and d = 2 <R>."""
    mean_r2 = mean_r ** 2 + (r_max - r_min) ** 2 / 12.0
    return math.sqrt(math.pi * mean_r2) / (2.0 * mean_r)
