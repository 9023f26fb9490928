"""Between lvspc and Gymnasium, each way: lvspc envs exported as Gymnasium envs, Gymnasium envs imported as complex envs."""
