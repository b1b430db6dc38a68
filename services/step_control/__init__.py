"""Step control: the step queue state machine, StepControllerPlugin and the walking-controller plugins."""
