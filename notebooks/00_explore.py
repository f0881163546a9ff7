# ---
# jupyter:
#   jupytext:
#     cell_metadata_filter: tags,-all
#     notebook_metadata_filter: kernelspec,-jupytext.text_representation
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Explore variable-spot IBF by hand (teaching)
#
# A line of 300 mm is scanned at a **constant speed** while the diaphragm changes the
# spot's width $\Phi_1$. Set $\Phi_1$ at a few points along the line (sliders), the scan
# speed, the fixed width $\Phi_2$ and the etch rate, and watch (a) the removal function
# (eq. 3: narrower and weaker as the aperture closes), (b) the aperture profile and whether
# the diaphragm's motor (Table 1: 0.6 mm/s, 0.03 mm/s$^2$) can follow it, (c) the track of
# the removal function in the (s, t) plane (fig. 3b), and (d) the removal
# $R(s) = r_{etch} T_{etch}(s)$ (eqs. 4-5) against the fig. 5 target.
#
# **optimise** runs the paper's solver (pattern search on S-curves) on the same target and
# draws its profile next to yours. The **scan** tab plays the scan: the spot moves along
# the line and the removal builds up; the toggle puts the conventional way to the same
# removal beside it (a fixed spot, the speed varied instead). The code is hidden (click
# the bar on the left of a cell to show it). Executed without a browser (`make
# reproduce`, papermill) the notebook draws the static figure and builds no widgets.

# %% tags=["parameters", "hide-input"]
figures_dir = "../figures"
tables_dir = "../paper_tables"
control_phi1_mm = None
n_controls = 7
v_scan_mm_s = 1.1
phi2_mm = 36.0
r_etch_nm_s = 1.0
interactive = True
animation_frames = 40

# %% tags=["hide-input"]
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import display

from vsibf.core import TABLE1
from vsibf.figures import save_figure
from vsibf.figures.explore import fig00_explore, fig00_scan_frame
from vsibf.line import (
    aperture_guess_mm,
    fig5_demo_target,
    fixed_spot_line,
    hand_set_line,
    headless,
    line_problem,
    optimize_line,
)

lim = TABLE1.limits
s = np.arange(0.0, 300.5, 1.0)
target_s = fig5_demo_target(s)
if control_phi1_mm is None:  # start from the plateau inversion of the target (eq. 4)
    cs = np.linspace(0.0, 300.0, n_controls)
    control_phi1_mm = aperture_guess_mm(
        np.interp(cs, s, target_s), v_scan_mm_s, phi2_mm, lim.phi_max_mm, lim
    ).round(1)


def make_line(phis, v, phi2, rate):
    return hand_set_line(phis, v_scan_mm_s=v, phi2_mm=phi2, r_etch_nm_s=rate, limits=lim)


def fixed_for(line):
    """The conventional scan for the same removal: the widest spot, the speed varied."""
    removal = np.maximum(line.removal_nm, 1e-3 * float(line.removal_nm.max()))
    return fixed_spot_line(
        line.s_mm,
        removal,
        phi1_mm=lim.phi_max_mm,
        phi2_mm=line.phi2_mm,
        r_etch_nm_s=line.r_etch_nm_s,
        phi0_mm=lim.phi_max_mm,
    )


line = make_line(control_phi1_mm, v_scan_mm_s, phi2_mm, r_etch_nm_s)
fig = fig00_explore(line, target_nm=r_etch_nm_s * target_s)
save_figure(fig, "fig00_explore", figures_dir)
live = interactive and not headless()  # the runner (papermill) has no frontend for widgets
if live:
    plt.close(fig)  # the app below draws it; shown once

# %% tags=["hide-input"]
if live:
    import io

    import ipywidgets as widgets

    def knob(value, lo, hi, step, label):
        return widgets.FloatSlider(
            value=float(value),
            min=lo,
            max=hi,
            step=step,
            description=label,
            continuous_update=False,
            style={"description_width": "7em"},
            layout=widgets.Layout(width="330px"),
        )

    controls_mm = np.linspace(0.0, 300.0, len(control_phi1_mm))
    knobs = [
        knob(p, lim.phi_min_mm, lim.phi_max_mm, 0.5, f"Φ1 @ {c:.0f} mm")
        for c, p in zip(controls_mm, control_phi1_mm)
    ]
    v_knob = knob(v_scan_mm_s, 0.2, 3.0, 0.05, "v (mm/s)")
    w_knob = knob(phi2_mm, 6.0, lim.phi_max_mm, 1.0, "Φ2 (mm)")
    r_knob = knob(r_etch_nm_s, 0.2, 3.0, 0.1, "rate (nm/s)")
    mode = widgets.ToggleButtons(
        options=["variable spot", "+ fixed spot, variable speed"],
        description="scan",
        style={"button_width": "210px"},
    )
    optimise = widgets.Button(description="optimise", icon="cogs", button_style="info")
    status = widgets.HTML("")
    frame = widgets.IntSlider(0, 0, animation_frames, 1, description="frame")
    play = widgets.Play(min=0, max=animation_frames, step=1, interval=500, description="play")
    widgets.jslink((play, "value"), (frame, "value"))
    # Figures go to Image widgets as PNG (no Output capture: redraws replace, never pile up).
    out_line, out_scan = widgets.Image(format="png"), widgets.Image(format="png")
    scan_info = widgets.HTML("")
    state = {"solver": None}

    def png(fig) -> bytes:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
        plt.close(fig)
        return buf.getvalue()

    def current():
        return make_line([k.value for k in knobs], v_knob.value, w_knob.value, r_knob.value)

    def draw_line(*_):
        ln = current()
        sol = state["solver"]
        if sol is not None and (sol.v_scan_mm_s, sol.phi2_mm) != (ln.v_scan_mm_s, ln.phi2_mm):
            state["solver"] = sol = None  # the optimiser's answer was for other settings
        out_line.value = png(
            fig00_explore(ln, target_nm=ln.r_etch_nm_s * target_s, solver=sol, figsize=(9, 6.2))
        )

    def draw_scan(*_):
        ln = current()
        fixed = fixed_for(ln) if mode.index == 1 else None
        t = frame.value / animation_frames * float(ln.t_s[-1])
        scan_info.value = f"variable spot: the scan takes {ln.t_s[-1]:.0f} s" + (
            f"; fixed spot: {fixed.t_s[-1]:.0f} s, stage speed "
            f"{fixed.speed_mm_s.min():.2f}-{fixed.speed_mm_s.max():.2f} mm/s"
            if fixed is not None
            else ""
        )
        out_scan.value = png(fig00_scan_frame(ln, t, fixed=fixed, figsize=(9, 4.6)))

    def run_optimiser(_):
        status.value = "optimising ..."
        ln = current()
        problem = line_problem(
            s, target_s, phi2_mm=ln.phi2_mm, v_scan_mm_s=ln.v_scan_mm_s, limits=lim
        )
        state["solver"] = optimize_line(problem, max_iter=40)
        status.value = f"optimiser: RMSD {ln.r_etch_nm_s * state['solver'].rmsd_s:.2f} nm"
        draw_line()

    for k in [*knobs, v_knob, w_knob, r_knob]:
        k.observe(draw_line, "value")
        k.observe(draw_scan, "value")
    mode.observe(draw_scan, "value")
    frame.observe(draw_scan, "value")
    optimise.on_click(run_optimiser)
    tabs = widgets.Tab(
        [out_line, widgets.VBox([widgets.HBox([play, frame, mode]), scan_info, out_scan])]
    )
    tabs.set_title(0, "line")
    tabs.set_title(1, "scan")
    panel = widgets.VBox(
        [
            widgets.HTML("<b>Φ1 along the line (mm)</b>"),
            *knobs,
            widgets.HTML("<b>scan</b>"),
            v_knob,
            w_knob,
            r_knob,
            widgets.HBox([optimise, status]),
        ],
        layout=widgets.Layout(width="350px"),
    )
    display(widgets.HBox([panel, tabs]))
    draw_line()
    draw_scan()

# %% [markdown]
# ## Exercises
#
# **1.** Set every $\Phi_1$ slider to 20 mm. How does the removal in the middle of the line
# change when you halve the scan speed $v$? And when you close all the apertures to 10 mm?

# %% [markdown]
# <details><summary><b>Answer 1</b> (click)</summary>
#
# Far from the ends the etching time is the plateau of eq. 4,
# $T = \frac{\Phi_1\Phi_2}{\Phi_0^2}\,1.0645\,\Phi_1 / v$: halving $v$ doubles the removal;
# closing $\Phi_1$ from 20 to 10 mm divides it by 4 ($\Phi_1^2$: the spot is both weaker and
# narrower).
# </details>

# %% [markdown]
# **2.** Make the profile steep: alternate 3 mm and 36 mm along the line. What does panel
# (b) say, and why does scanning faster make it worse?

# %% [markdown]
# <details><summary><b>Answer 2</b> (click)</summary>
#
# The title turns red: the motor cannot follow. The aperture's speed is
# $v\,d\Phi_1/ds$ and its acceleration $v^2\,d^2\Phi_1/ds^2$, so at twice the scan speed
# the diaphragm must move twice as fast and accelerate four times as hard (Table 1 allows
# 0.6 mm/s and 0.03 mm/s$^2$).
# </details>

# %% [markdown]
# **3.** Press **optimise**, then open the **scan** tab with the toggle on
# "+ fixed spot, variable speed" and play. Which of the two ways to the same removal takes
# less time, and what does the conventional one ask of its stage instead?

# %% [markdown]
# <details><summary><b>Answer 3</b> (click)</summary>
#
# The optimiser's profile follows the target more closely than a hand-set one (its RMSD is
# in panel (d)). The fixed spot (the widest, 36 mm) etches faster, so its stage must move
# faster where little is to be removed and slow down where much is: the scan is shorter,
# but the stage changes speed all along the line, while the variable spot keeps the speed
# constant and moves only the diaphragm.
# </details>
