"""The randomized flight campaign: drawn scenarios and conditions (:mod:`.draws`), flown by bench/fly_campaign.py."""
