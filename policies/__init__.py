"""Policy families, one folder each (`configuration_*`, `modeling_*`, `processor_*`), plus shared
pieces in their own package (`primitives/` for BIP and ProMP). Each family is declared here by
name and module path and imported only when used; its package docstring is its one-line summary."""

from mmhub.registry import POLICIES

POLICIES.declare("bc", "mmhub.policies.bc.modeling_bc:BCPolicy")
POLICIES.declare("bip", "mmhub.policies.bip.modeling_bip:BIPPolicy")
POLICIES.declare("captioner", "mmhub.policies.captioner.modeling_captioner:CaptionerPolicy")
POLICIES.declare("detector", "mmhub.policies.detector.modeling_detector:DetectorPolicy")
POLICIES.declare("dpm", "mmhub.policies.dpm.modeling_dpm:DPMPolicy")
POLICIES.declare(
    "lang_visuomotor", "mmhub.policies.lang_visuomotor.modeling_lang_visuomotor:LangVisuomotorPolicy"
)
POLICIES.declare("oracle", "mmhub.policies.oracle.modeling_oracle:OraclePolicy")
POLICIES.declare("reward", "mmhub.policies.reward.modeling_reward:RewardPolicy")
POLICIES.declare("promp", "mmhub.policies.promp.modeling_promp:ProMPPolicy")
