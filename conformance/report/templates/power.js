// power.html has no behaviour: a static table.
